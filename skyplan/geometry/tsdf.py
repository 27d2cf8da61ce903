"""Weighted TSDF fusion on an Open3D ``VoxelBlockGrid`` (CPU) and per-pixel observation weights.

Open3D's built-in ``VoxelBlockGrid.integrate`` averages every observation with weight 1. The
paper (§3.1) weights observations by scanning distance and angle, so :class:`WeightedTSDF`
runs its own integration kernel: Open3D finds and activates the blocks a frame touches (C++),
and the per-voxel projection and weighted running average run as a few numpy passes over the
voxels of those blocks, writing into the grid's attribute buffers in place. Voxel positions are
built per block (block origin + a fixed table of in-block offsets), which avoids Open3D's
per-voxel coordinate tensor and a general 3x3 matmul over every voxel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import open3d.core as o3c
from scipy import ndimage


def incidence_cosine(depth: np.ndarray, K: np.ndarray, window: int = 5) -> np.ndarray:
    """|cos| of the angle between each pixel's ray and the surface normal of the depth image.

    The depth is box-smoothed over valid pixels (``window``), back-projected, and the normal is
    the cross product of horizontal and vertical differences; each uses the one-sided difference
    (left or right, up or down) with the smaller step, so depth edges do not tilt the normal.
    Pixels without a usable neighbour get 0 (treated as grazing).
    """
    d = np.asarray(depth, np.float32)
    valid = d > 0
    if window > 1:
        num = ndimage.uniform_filter(d, window, mode="nearest")
        den = ndimage.uniform_filter(valid.astype(np.float32), window, mode="nearest")
        ds = np.where(valid, num / np.maximum(den, 1e-6), 0.0).astype(np.float32)
    else:
        ds = d
    h, w = d.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    rx = ((np.arange(w, dtype=np.float32) - cx) / fx)[None, :]
    ry = ((np.arange(h, dtype=np.float32) - cy) / fy)[:, None]
    P = np.stack([ds * rx, ds * ry, ds], axis=-1)  # camera-frame points (h, w, 3)

    def one_sided(axis: int) -> np.ndarray:
        fwd = np.zeros_like(P)
        bwd = np.zeros_like(P)
        okf = np.zeros((h, w), bool)
        okb = np.zeros((h, w), bool)
        if axis == 1:
            fwd[:, :-1] = P[:, 1:] - P[:, :-1]
            okf[:, :-1] = valid[:, 1:] & valid[:, :-1]
            bwd[:, 1:] = fwd[:, :-1]
            okb[:, 1:] = okf[:, :-1]
        else:
            fwd[:-1] = P[1:] - P[:-1]
            okf[:-1] = valid[1:] & valid[:-1]
            bwd[1:] = fwd[:-1]
            okb[1:] = okf[:-1]
        nf = np.where(okf, np.einsum("ijk,ijk->ij", fwd, fwd), np.inf)
        nb = np.where(okb, np.einsum("ijk,ijk->ij", bwd, bwd), np.inf)
        use_f = nf <= nb
        out = np.where(use_f[..., None], fwd, bwd)
        out[~(okf | okb)] = 0.0
        return out

    n = np.cross(one_sided(1), one_sided(0))
    ray = np.stack([np.broadcast_to(rx, (h, w)), np.broadcast_to(ry, (h, w)),
                    np.ones((h, w), np.float32)], axis=-1)
    num = np.abs(np.einsum("ijk,ijk->ij", n, ray))
    den = np.linalg.norm(n, axis=-1) * np.linalg.norm(ray, axis=-1)
    cos = np.where(den > 0, num / np.maximum(den, 1e-12), 0.0)
    return np.where(valid, cos, 0.0).astype(np.float32)


def observation_weights(depth: np.ndarray, K: np.ndarray, *, sigma_per_z2: float,
                        noise_floor_m: float, min_incidence: float, window: int = 5,
                        cos: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel TSDF weight: inverse stereo depth variance times the incidence cosine.

    ``w = cos(theta) / (1 + (sigma_z(z) / sigma_0)^2)`` with the stereo noise
    ``sigma_z = z^2 sigma_d / (f b) = sigma_per_z2 * z^2`` and the noise floor ``sigma_0``: 1 for
    a frontal pixel whose noise is at the floor, falling as z^-4 with distance and as
    cos(theta) (clamped at ``min_incidence``) towards grazing. ``cos``: precomputed
    :func:`incidence_cosine`.
    """
    d = np.asarray(depth, np.float32)
    s = (d * d) * np.float32(sigma_per_z2 / noise_floor_m)
    w_depth = 1.0 / (1.0 + s * s)
    if cos is None:
        cos = incidence_cosine(d, K, window)
    w = w_depth * np.maximum(cos, np.float32(min_incidence))
    return np.where(d > 0, w, 0.0).astype(np.float32)


class WeightedTSDF:
    """A TSDF ``VoxelBlockGrid`` (attributes ``tsdf``, ``weight``, float32) on the CPU."""

    def __init__(self, voxel_size: float, trunc_voxels: float, block_resolution: int = 8,
                 block_count: int = 20000, depth_max: float = 15.0):
        self.voxel_size = float(voxel_size)
        self.trunc_voxels = float(trunc_voxels)
        self.trunc = self.voxel_size * self.trunc_voxels
        self.res = int(block_resolution)
        self.depth_max = float(depth_max)
        self.device = o3c.Device("CPU:0")
        self.vbg = o3d.t.geometry.VoxelBlockGrid(
            ["tsdf", "weight"], [o3c.float32, o3c.float32], [[1], [1]], self.voxel_size,
            self.res, int(block_count), self.device)
        r = self.res
        # in-block voxel order of Open3D: linear index = x + y*r + z*r*r
        zz, yy, xx = np.meshgrid(np.arange(r), np.arange(r), np.arange(r), indexing="ij")
        self._local = (np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
                       * self.voxel_size).astype(np.float32)
        self.frames = 0

    # integration ------------------------------------------------------------------------
    def _blocks(self, depth: np.ndarray, K: np.ndarray, cam_T_world: np.ndarray):
        img = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(depth, np.float32)))
        Kt = o3c.Tensor(np.asarray(K, np.float64))
        Et = o3c.Tensor(np.asarray(cam_T_world, np.float64))
        blocks = self.vbg.compute_unique_block_coordinates(
            img, Kt, Et, 1.0, self.depth_max, self.trunc_voxels)
        return img, Kt, Et, blocks

    def integrate(self, depth: np.ndarray, K: np.ndarray, world_T_cam: np.ndarray,
                  weight: np.ndarray | None = None) -> None:
        """Fuse one metric z-depth image (0 = none); ``weight`` per pixel, None = unit weights."""
        depth = np.asarray(depth, np.float32)
        depth = np.where(depth <= self.depth_max, depth, np.float32(0.0))
        cam_T_world = np.linalg.inv(np.asarray(world_T_cam, float))
        img, Kt, Et, blocks = self._blocks(depth, K, cam_T_world)
        self.frames += 1
        if blocks.shape[0] == 0:
            return
        if weight is None:
            self.vbg.integrate(blocks, img, Kt, Et, 1.0, self.depth_max, self.trunc_voxels)
            return
        hm = self.vbg.hashmap()
        hm.activate(blocks)
        buf, _ = hm.find(blocks)
        # attribute buffers may move when the hash map grows: take views after activation
        tsdf = self.vbg.attribute("tsdf").numpy().reshape(-1)
        wsum = self.vbg.attribute("weight").numpy().reshape(-1)
        keys = blocks.numpy().astype(np.float32)
        bidx = buf.numpy().astype(np.int64)

        h, w = depth.shape
        P = (np.asarray(K, float) @ cam_T_world[:3]).astype(np.float32)  # 3x4 projection
        A = P[:, :3]
        borig = (keys * np.float32(self.res * self.voxel_size)) @ A.T + P[:, 3]  # (M, 3)
        loc = self._local @ A.T  # (r^3, 3)
        z = (borig[:, 2:3] + loc[None, :, 2]).ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            iz = 1.0 / z
            u = np.rint((borig[:, 0:1] + loc[None, :, 0]).ravel() * iz)
            v = np.rint((borig[:, 1:2] + loc[None, :, 1]).ravel() * iz)
        # padded images: a one-pixel zero border absorbs every out-of-frame projection
        ui = np.clip(u, -1, w).astype(np.int32) + 1
        vi = np.clip(v, -1, h).astype(np.int32) + 1
        lin = vi * (w + 2) + ui
        dpad = np.zeros((h + 2, w + 2), np.float32)
        dpad[1:-1, 1:-1] = depth
        dr = dpad.ravel()[lin]
        sdf = dr - z
        sel = np.flatnonzero((sdf >= -self.trunc) & (dr > 0) & (z > 0))
        if sel.size == 0:
            return
        wpad = np.zeros((h + 2, w + 2), np.float32)
        wpad[1:-1, 1:-1] = weight
        wp = wpad.ravel()[lin[sel]]
        s = np.minimum(sdf[sel], self.trunc) * np.float32(1.0 / self.trunc)
        r3 = self.res ** 3
        flat = bidx[sel // r3] * r3 + (sel % r3)
        w0 = wsum[flat]
        w1 = w0 + wp
        keep = w1 > 0
        if not keep.all():
            flat, w0, w1, s, wp = flat[keep], w0[keep], w1[keep], s[keep], wp[keep]
        tsdf[flat] = (tsdf[flat] * w0 + s * wp) / w1
        wsum[flat] = w1

    # results ----------------------------------------------------------------------------
    @property
    def n_blocks(self) -> int:
        return int(self.vbg.hashmap().size())

    def n_observed_voxels(self) -> int:
        """Voxels with a positive accumulated weight."""
        buf = self.vbg.hashmap().active_buf_indices().numpy().astype(np.int64)
        wt = self.vbg.attribute("weight").numpy().reshape(-1, self.res ** 3)
        return int(np.count_nonzero(wt[buf] > 0))

    def behind_surface(self, min_weight: float) -> np.ndarray:
        """Positions (N, 3) of observed voxels behind a surface (tsdf < 0, weight >= min)."""
        if self.n_blocks == 0:
            return np.zeros((0, 3))
        hm = self.vbg.hashmap()
        buf = hm.active_buf_indices().numpy().astype(np.int64)
        keys = hm.key_tensor().numpy()[buf].astype(np.float64)
        r3 = self.res ** 3
        tsdf = self.vbg.attribute("tsdf").numpy().reshape(-1, r3)[buf]
        wt = self.vbg.attribute("weight").numpy().reshape(-1, r3)[buf]
        b, v = np.nonzero((tsdf < 0) & (wt >= max(min_weight, 1e-12)))
        return keys[b] * (self.res * self.voxel_size) + self._local[v].astype(np.float64)

    def surface(self, weight_threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """Zero-crossing points (N, 3) and unit normals from the TSDF gradient (outward)."""
        if self.n_blocks == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        pc = self.vbg.extract_point_cloud(float(weight_threshold))
        if "positions" not in pc.point or pc.point.positions.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        pts = pc.point.positions.numpy().astype(np.float64)
        nrm = pc.point.normals.numpy().astype(np.float64)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        return pts, nrm

    def mesh(self, weight_threshold: float) -> o3d.geometry.TriangleMesh:
        """Marching-cubes mesh of the zero level set, triangles wound outward."""
        if self.n_blocks == 0:
            return o3d.geometry.TriangleMesh()
        m = self.vbg.extract_triangle_mesh(float(weight_threshold)).to_legacy()
        m.compute_vertex_normals()
        return m

    def save(self, path: str | Path) -> None:
        self.vbg.save(str(path))
