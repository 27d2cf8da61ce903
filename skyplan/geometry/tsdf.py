"""Weighted TSDF fusion on an Open3D ``VoxelBlockGrid`` (CPU) and per-pixel observation weights.

Open3D's built-in ``VoxelBlockGrid.integrate`` averages every observation with weight 1. The
paper (§3.1) weights observations by scanning distance and angle, so :class:`WeightedTSDF`
runs its own integration kernel: Open3D finds and activates the blocks a frame touches (C++),
and the per-voxel projection and weighted running average run as a few numpy passes over the
voxels of those blocks, writing into the grid's attribute buffers in place. Voxel positions are
built per block (block origin + a fixed table of in-block offsets), which avoids Open3D's
per-voxel coordinate tensor and a general 3x3 matmul over every voxel; the blocks are
processed in cache-sized chunks on a thread pool (numpy releases the GIL), since Open3D's own
kernel is multi-threaded too. Chunks never share a block, so their updates never collide.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import open3d.core as o3c

from skyplan.geometry.jit import default_threads, nb
from skyplan.geometry.sampling import canonical_order

_BIG = np.float32(1e30)
BLOCK_CHUNK = 20_000  # voxel blocks read at once by the whole-grid queries
NO_DEPTH = np.float32(-1e6)  # depth read for pixels without depth, outside the image


@nb.njit(cache=True)
def _box_sum(p, k):
    """Sum over the k x k window centred on each pixel of the image that ``p`` holds with
    k // 2 zero columns either side: rows, then columns, each window summed in order."""
    r = k // 2
    h, w = p.shape[0], p.shape[1] - 2 * r
    rows = np.zeros((h + 2 * r, w), np.float32)
    for y in range(h):
        for x in range(w):
            rows[y + r, x] = p[y, x]
        for i in range(1, k):
            for x in range(w):
                rows[y + r, x] += p[y, x + i]
    out = rows[0:h].copy()
    for y in range(h):
        for i in range(1, k):
            for x in range(w):
                out[y, x] += rows[y + i, x]
    return out


@nb.njit(cache=True)
def _gradient(fwd, bwd):
    """Depth derivative from the one-sided differences: the central difference where they
    agree, else the one of smaller magnitude, so a depth edge on one side does not tilt the
    normal; ``_BIG`` where neither neighbour is valid."""
    half = np.float32(0.5)
    af, ab = abs(fwd), abs(bwd)
    g = fwd if af <= ab else bwd
    # both sides on one smooth surface (they agree): the central difference, exact to 2nd order
    return half * (fwd + bwd) if abs(fwd - bwd) <= half * (af + ab) else g


@nb.njit(cache=True)
def _incidence_cosine(d, fx, fy, cx, cy, window):
    h, w = d.shape
    one = np.float32(1.0)
    zero = np.float32(0.0)
    big = np.float32(1e30)
    valid = d > 0
    z = d
    if window > 1:  # mean of the valid depths in each window; 0 at invalid pixels
        r = window // 2
        pn = np.zeros((h, w + 2 * r), np.float32)
        pd = np.zeros((h, w + 2 * r), np.float32)
        for y in range(h):
            for x in range(w):
                if valid[y, x]:
                    pn[y, x + r] = d[y, x]
                    pd[y, x + r] = one
        num = _box_sum(pn, window)
        den = _box_sum(pd, window)
        z = np.empty((h, w), np.float32)
        for y in range(h):
            for x in range(w):
                z[y, x] = num[y, x] / max(den[y, x], one) if valid[y, x] else zero
    # one-sided differences between valid neighbours, _BIG elsewhere and off the image
    ex = np.full((h, w + 1), big, np.float32)
    ey = np.full((h + 1, w), big, np.float32)
    for y in range(h):
        for x in range(w):
            if x > 0 and valid[y, x] and valid[y, x - 1]:
                ex[y, x] = z[y, x] - z[y, x - 1]
            if y > 0 and valid[y, x] and valid[y - 1, x]:
                ey[y, x] = z[y, x] - z[y - 1, x]
    out = np.zeros((h, w), np.float32)
    for y in range(h):
        ry = (np.float32(y) + np.float32(0.5) - cy) / fy
        for x in range(w):
            if not valid[y, x]:
                continue
            zu = _gradient(ex[y, x + 1], ex[y, x])
            zv = _gradient(ey[y + 1, x], ey[y, x])
            if not (abs(zu) < big and abs(zv) < big):
                continue
            rx = (np.float32(x) + np.float32(0.5) - cx) / fx
            a = fx * zu
            b = fy * zv
            c = a * rx + b * ry + z[y, x]
            nn = np.sqrt((a * a + b * b + c * c) * (rx * rx + ry * ry + one))
            out[y, x] = min(z[y, x] / max(nn, np.float32(1e-12)), one)
    return out


def incidence_cosine(depth: np.ndarray, K: np.ndarray, window: int = 5,
                     downsample: int = 1) -> np.ndarray:
    """|cos| of the angle between each pixel's ray and the surface normal of the depth image.

    For z(u, v) seen through a pinhole, the normal is n ~ (-a, -b, a r_x + b r_y + z) with
    a = f_x dz/du, b = f_y dz/dv and the ray r = (r_x, r_y, 1), so cos = z / (|n| |r|). The depth
    is box-smoothed over valid pixels (``window``) first; each derivative is the one-sided
    difference (left or right, up or down) with the smaller magnitude, so depth edges do not
    tilt the normal. Pixels with no usable neighbour get 0 (treated as grazing). ``downsample`` = n
    computes on n x n pixel means (window / n) and repeats the result: n^2 times less work.
    """
    d = np.asarray(depth, np.float32)
    if downsample > 1:
        n = int(downsample)
        h0, w0 = d.shape
        hc, wc = h0 - h0 % n, w0 - w0 % n
        blk = d[:hc, :wc].reshape(hc // n, n, wc // n, n)
        cnt = (blk > 0).sum(axis=(1, 3))
        dm = np.where(cnt == n * n, blk.sum(axis=(1, 3)) / np.float32(n * n), np.float32(0.0))
        Kd = np.array(K, float)
        Kd[:2] /= n
        Kd[:2, 2] = K[:2, 2] / n  # pixel (u, v) covers [u, u+1): block i covers [n i, n i + n)
        small = incidence_cosine(np.ascontiguousarray(dm, np.float32), Kd,
                                 max(1, window // n + 1))
        full = np.zeros_like(d)
        full[:hc, :wc] = np.repeat(np.repeat(small, n, axis=0), n, axis=1)
        return np.where(d > 0, full, np.float32(0.0))
    return _incidence_cosine(d, np.float32(K[0, 0]), np.float32(K[1, 1]), np.float32(K[0, 2]),
                             np.float32(K[1, 2]), int(window))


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
    d = np.ascontiguousarray(depth, np.float32)
    if cos is None:
        cos = incidence_cosine(d, K, window)
    return _weights(d, np.ascontiguousarray(cos, np.float32),
                    np.float32(sigma_per_z2 / noise_floor_m), np.float32(min_incidence))


@nb.njit(cache=True)
def _weights(d, cos, k, min_cos):
    """float32 weights as the numpy formulation: (1 / (1 + s^2)) max(cos, min), s = k d^2."""
    out = np.zeros(d.shape, np.float32)
    one = np.float32(1.0)
    for y in range(d.shape[0]):
        for x in range(d.shape[1]):
            if d[y, x] > 0:
                s = (d[y, x] * d[y, x]) * k
                out[y, x] = (one / (one + s * s)) * max(cos[y, x], min_cos)
    return out


def numba_threads(n: int) -> int:
    """``n`` capped at the threads numba started with (``NUMBA_NUM_THREADS``)."""
    return max(1, min(int(n), nb.config.NUMBA_NUM_THREADS))


@nb.njit(parallel=True, cache=True)
def _weighted_update(dflat, wflat, w, h, borig, loc, bidx, tsdf, wsum, trunc, inv_trunc):
    """Weighted running-average update of every voxel of the blocks ``bidx`` (in parallel
    over blocks; a block is one thread's, so the result does not depend on the threads).

    Voxel j of block m projects to ``borig[m] + loc[j]`` (homogeneous pixel coordinates);
    ``dflat`` / ``wflat`` are the one-pixel padded depth and weight images, row length w + 2.
    All arithmetic is float32, in the order of the numpy formulation it replaced (no
    fast-math), so it rounds the same.
    """
    one = np.float32(1.0)
    lo = np.float32(-1.0)
    eps = np.float32(1e-6)
    fw = np.float32(w)
    fh = np.float32(h)
    ntr = -trunc
    r3 = loc.shape[0]
    for m in nb.prange(borig.shape[0]):
        b0, b1, b2 = borig[m, 0], borig[m, 1], borig[m, 2]
        row = bidx[m]
        for j in range(r3):
            z = b2 + loc[j, 2]
            if not z > 0:
                continue
            iz = one / max(z, eps)
            u = (b0 + loc[j, 0]) * iz
            v = (b1 + loc[j, 1]) * iz
            # pixel (u, v) covers [u, u+1): padded index floor(x) + 1 = int(x + 1), x >= -1
            u = min(max(u, lo), fw) + one
            v = min(max(v, lo), fh) + one
            lin = np.int64(np.int32(v)) * (w + 2) + np.int64(np.int32(u))
            sdf = dflat[lin] - z
            if sdf >= ntr:
                wp = wflat[lin]
                s = min(sdf, trunc) * inv_trunc
                w0 = wsum[row, j]
                w1 = w0 + wp
                tsdf[row, j] = (tsdf[row, j] * w0 + s * wp) / w1
                wsum[row, j] = w1


@nb.njit(cache=True)
def _crossing(to, ti, wi, thr, x, y, z, axis, vs, out, pos, fill):
    """Open3D's zero crossing between a voxel (tsdf ``to``, grid index x, y, z) and its +axis
    neighbour (``ti``, weight ``wi``), by its float32 arithmetic; returns the next row."""
    if wi > thr and ti * to < 0:
        if fill:
            ratio = (np.float32(0.0) - to) / (ti - to)
            out[pos, 0] = vs * (np.float32(x) + ratio) if axis == 0 else vs * np.float32(x)
            out[pos, 1] = vs * (np.float32(y) + ratio) if axis == 1 else vs * np.float32(y)
            out[pos, 2] = vs * (np.float32(z) + ratio) if axis == 2 else vs * np.float32(z)
        return pos + 1
    return pos


@nb.njit(parallel=True, cache=True)
def _weak_scan(rows, keys, nbr, tsdf, wt, r, vs, thr, minw, rv, loc, cj, start, out, fill):
    """Per block ``m`` (grid row ``rows[m]``, key ``keys[m]``, +x/+y/+z neighbour rows
    ``nbr[m]``, -1 = none): the zero crossings of ``VoxelBlockGrid.extract_point_cloud`` at
    weight ``thr`` (both voxels' weights > thr, tsdf signs differ) and the voxels behind a
    surface (tsdf < 0, weight >= ``minw``). ``fill`` False: counts per block into ``start``;
    True: the points, from row ``start[m]`` on."""
    r2 = r * r
    for m in nb.prange(rows.shape[0]):
        b = rows[m]
        pos = start[m] if fill else 0
        kx, ky, kz = np.int64(keys[m, 0]), np.int64(keys[m, 1]), np.int64(keys[m, 2])
        for j in range(r2 * r):
            to, wo = tsdf[b, j], wt[b, j]
            if to < 0 and wo >= minw:
                if fill:
                    out[pos, 0] = np.float64(kx) * rv + np.float64(loc[j, 0])
                    out[pos, 1] = np.float64(ky) * rv + np.float64(loc[j, 1])
                    out[pos, 2] = np.float64(kz) * rv + np.float64(loc[j, 2])
                pos += 1
            if not wo > thr:
                continue
            xv, yv, zv = cj[j, 0], cj[j, 1], cj[j, 2]
            x, y, z = kx * r + xv, ky * r + yv, kz * r + zv
            for axis in range(3):
                c = xv if axis == 0 else (yv if axis == 1 else zv)
                stride = 1 if axis == 0 else (r if axis == 1 else r2)
                if c + 1 < r:
                    bi, ji = b, j + stride
                else:
                    bi, ji = nbr[m, axis], j - (r - 1) * stride
                    if bi < 0:
                        continue
                pos = _crossing(to, tsdf[bi, ji], wt[bi, ji], thr, x, y, z, axis, vs, out,
                                pos, fill)
        if not fill:
            start[m] = pos


@nb.njit(cache=True)
def _lin(xo, yo, zo, m, nbr27, r):
    """Flat voxel index of in-block coordinates (xo, yo, zo) of block ``m`` (each in
    [-1, r]: a voxel of a neighbouring block), -1 where that block is absent (Open3D's
    ``DeviceGetLinearIdx``)."""
    if 0 <= xo < r and 0 <= yo < r and 0 <= zo < r:
        return ((nbr27[m, 13] * r + zo) * r + yo) * r + xo
    dx = -1 if xo < 0 else (1 if xo >= r else 0)
    dy = -1 if yo < 0 else (1 if yo >= r else 0)
    dz = -1 if zo < 0 else (1 if zo >= r else 0)
    b = nbr27[m, (dx + 1) + (dy + 1) * 3 + (dz + 1) * 9]
    if b < 0:
        return -1
    return ((b * r + zo - dz * r) * r + yo - dy * r) * r + xo - dx * r


@nb.njit(cache=True)
def _normal_at(flat, xo, yo, zo, m, nbr27, r, n):
    """Open3D's ``DeviceGetNormal``: central tsdf differences into ``n``, each component left
    as it was where either neighbour's block is absent."""
    p, q = _lin(xo + 1, yo, zo, m, nbr27, r), _lin(xo - 1, yo, zo, m, nbr27, r)
    if p >= 0 and q >= 0:
        n[0] = flat[p] - flat[q]
    p, q = _lin(xo, yo + 1, zo, m, nbr27, r), _lin(xo, yo - 1, zo, m, nbr27, r)
    if p >= 0 and q >= 0:
        n[1] = flat[p] - flat[q]
    p, q = _lin(xo, yo, zo + 1, m, nbr27, r), _lin(xo, yo, zo - 1, m, nbr27, r)
    if p >= 0 and q >= 0:
        n[2] = flat[p] - flat[q]


@nb.njit(parallel=True, cache=True)
def _surface_scan(keys, nbr27, flat, wflat, r, vs, thr, cj, start, pts, nrm, fill):
    """``VoxelBlockGrid.extract_point_cloud(thr)`` by its float32 arithmetic, block by block:
    ``fill`` False counts each block's points into ``start``; True writes its points and
    normals from row ``start[m]`` on. (As Open3D, a voxel's edge normal keeps the components
    of its previous edge's where a neighbour block is missing.)"""
    r2 = r * r
    one = np.float32(1.0)
    for m in nb.prange(keys.shape[0]):
        pos = start[m] if fill else 0
        kx, ky, kz = np.int64(keys[m, 0]), np.int64(keys[m, 1]), np.int64(keys[m, 2])
        no = np.zeros(3, np.float32)
        ne = np.zeros(3, np.float32)
        base = nbr27[m, 13] * r2 * r
        for j in range(r2 * r):
            wo = wflat[base + j]
            if not wo > thr:
                continue
            to = flat[base + j]
            xv, yv, zv = cj[j, 0], cj[j, 1], cj[j, 2]
            if fill:
                no[:] = 0
                ne[:] = 0
                _normal_at(flat, xv, yv, zv, m, nbr27, r, no)
            for axis in range(3):
                ax, ay, az = np.int64(axis == 0), np.int64(axis == 1), np.int64(axis == 2)
                li = _lin(xv + ax, yv + ay, zv + az, m, nbr27, r)
                if li < 0:
                    continue
                ti = flat[li]
                if not (wflat[li] > thr and ti * to < 0):
                    continue
                if fill:
                    ratio = (np.float32(0.0) - to) / (ti - to)
                    pts[pos, 0] = vs * (np.float32(kx * r + xv) + ratio * np.float32(ax))
                    pts[pos, 1] = vs * (np.float32(ky * r + yv) + ratio * np.float32(ay))
                    pts[pos, 2] = vs * (np.float32(kz * r + zv) + ratio * np.float32(az))
                    _normal_at(flat, xv + ax, yv + ay, zv + az, m, nbr27, r, ne)
                    nx = (one - ratio) * no[0] + ratio * ne[0]
                    ny = (one - ratio) * no[1] + ratio * ne[1]
                    nz = (one - ratio) * no[2] + ratio * ne[2]
                    # the float32 sum of squares, its square root and + 1e-5 in double
                    norm = np.float32(np.sqrt(np.float64(nx * nx + ny * ny + nz * nz)) + 1e-5)
                    nrm[pos, 0] = nx / norm
                    nrm[pos, 1] = ny / norm
                    nrm[pos, 2] = nz / norm
                pos += 1
        if not fill:
            start[m] = pos


def _block_neighbours(keys: np.ndarray) -> np.ndarray:
    """Row in ``keys`` (M, 3) of each block's 27 neighbours (M, 27), Open3D's order
    (dx + 1) + 3 (dy + 1) + 9 (dz + 1), -1 = none (entry 13: the block itself)."""
    off, span = np.int64(1 << 20), np.int64(1 << 21)
    k = keys.astype(np.int64) + off
    code = (k[:, 0] * span + k[:, 1]) * span + k[:, 2]
    order = np.argsort(code, kind="stable")
    sc = code[order]
    out = np.full((len(keys), 27), -1, np.int64)
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                q = code + (dx * span + dy) * span + dz
                i = np.minimum(np.searchsorted(sc, q), len(sc) - 1)
                out[:, (dx + 1) + 3 * (dy + 1) + 9 * (dz + 1)] = np.where(sc[i] == q, order[i], -1)
    return out


def _sortable(a: np.ndarray) -> np.ndarray:
    """uint64 keys that order as numpy sorts the float32 ``a`` (-0 = +0, NaNs last, equal)."""
    b = (np.asarray(a, np.float32) + np.float32(0.0)).view(np.uint32)  # -0 + 0 = +0
    k = np.where(b >> 31 == 1, ~b, b | np.uint32(1 << 31))
    return np.where(np.isnan(a), np.uint32(0xFFFFFFFF), k).astype(np.uint64)


def lex_order(*cols: np.ndarray) -> np.ndarray:
    """``np.lexsort(cols[::-1])`` of float32 columns (the first one primary): the same
    permutation from half as many stable sorts, two columns packed into each uint64 key."""
    keys = [_sortable(c) for c in cols]
    packed = [(keys[i] << np.uint64(32)) | keys[i + 1] if i + 1 < len(keys) else keys[i]
              for i in range(0, len(keys), 2)]
    return np.lexsort(packed[::-1])


def _lex_order64(v: np.ndarray) -> np.ndarray:
    """:func:`canonical_order` of float64 points (N, 3), by :func:`lex_order` when they are
    float32 values (Open3D's meshes: always), else by ``np.lexsort``."""
    v32 = v.astype(np.float32)
    if np.array_equal(v32, v, equal_nan=True):
        return lex_order(v32[:, 0], v32[:, 1], v32[:, 2])
    return canonical_order(v)


def canonical_mesh(m: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """The same triangle mesh with vertices in :func:`canonical_order` and triangles sorted
    (each rotated to start at its smallest vertex index, winding kept), colours and normals
    dropped: identical meshes extracted in any order come out identical."""
    v = np.asarray(m.vertices)
    t = np.asarray(m.triangles, np.int64)
    order = _lex_order64(v)
    rank = np.empty(len(v), np.int64)
    rank[order] = np.arange(len(v))
    t = rank[t]
    t = np.take_along_axis(t, (np.argmin(t, axis=1)[:, None] + np.arange(3)) % 3, axis=1)
    if len(v) < 1 << 21:  # the rows as one int64 key: one stable sort, not three
        t = t[np.argsort((t[:, 0] << 42) | (t[:, 1] << 21) | t[:, 2], kind="stable")]
    else:
        t = t[np.lexsort(t.T[::-1])]
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v[order]),
                                     o3d.utility.Vector3iVector(t.astype(np.int32)))


class WeightedTSDF:
    """A TSDF ``VoxelBlockGrid`` (attributes ``tsdf``, ``weight``, float32) on the CPU."""

    def __init__(self, voxel_size: float, trunc_voxels: float, block_resolution: int = 8,
                 block_count: int = 20000, depth_max: float = 15.0, threads: int = 0):
        self.voxel_size = float(voxel_size)
        self.trunc_voxels = float(trunc_voxels)
        self.trunc = self.voxel_size * self.trunc_voxels
        self.res = int(block_resolution)
        self.depth_max = float(depth_max)
        self.device = o3c.Device("CPU:0")
        self.vbg = self._new_grid(block_count)
        r = self.res
        # in-block voxel order of Open3D: linear index = x + y*r + z*r*r
        zz, yy, xx = np.meshgrid(np.arange(r), np.arange(r), np.arange(r), indexing="ij")
        self._coords = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1).astype(np.int64)
        self._local = (self._coords * self.voxel_size).astype(np.float32)
        self.frames = 0
        self.threads = numba_threads(threads or default_threads())

    def _new_grid(self, capacity: int) -> o3d.t.geometry.VoxelBlockGrid:
        """An empty grid of ``capacity`` blocks with this TSDF's attributes and voxels."""
        return o3d.t.geometry.VoxelBlockGrid(
            ["tsdf", "weight"], [o3c.float32, o3c.float32], [[1], [1]], self.voxel_size,
            self.res, int(capacity), self.device)

    def _grow(self, capacity: int) -> None:
        """Move the blocks into a grid of ``capacity`` blocks (Open3D's own rehash, when
        ``activate`` overflows, copies block by block: ~0.3 ms per block on the CPU)."""
        old = self.vbg
        hm = old.hashmap()
        buf = hm.active_buf_indices()
        keys = hm.key_tensor()[buf]
        new = self._new_grid(capacity)
        if keys.shape[0]:
            nh = new.hashmap()
            nh.activate(keys)
            nbuf, _ = nh.find(keys)
            src, dst = buf.numpy().astype(np.int64), nbuf.numpy().astype(np.int64)
            for name in ("tsdf", "weight"):
                new.attribute(name).numpy()[dst] = old.attribute(name).numpy()[src]
        self.vbg = new

    # integration ------------------------------------------------------------------------
    def _blocks(self, depth: np.ndarray, K: np.ndarray, cam_T_world: np.ndarray):
        img = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(depth, np.float32)))
        Kt = o3c.Tensor(np.asarray(K, np.float64))
        Et = o3c.Tensor(np.asarray(cam_T_world, np.float64))
        try:
            blocks = self.vbg.compute_unique_block_coordinates(
                img, Kt, Et, 1.0, self.depth_max, self.trunc_voxels)
        except RuntimeError:  # Open3D samples pixels sparsely: "no block is touched"
            blocks = self._blocks_of_points(depth, K, cam_T_world)
        return img, Kt, Et, blocks

    def _blocks_of_points(self, depth: np.ndarray, K: np.ndarray, cam_T_world: np.ndarray):
        """Blocks within the truncation distance of every valid pixel (for sparse frames)."""
        v, u = np.nonzero((depth > 0) & (depth <= self.depth_max))
        z = depth[v, u].astype(float)
        pc = np.stack([(u + 0.5 - K[0, 2]) / K[0, 0] * z, (v + 0.5 - K[1, 2]) / K[1, 1] * z, z],
                      axis=1)
        world_T_cam = np.linalg.inv(cam_T_world)
        pw = pc @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        pts = (pw[:, None, :] + self.trunc * corners[None]).reshape(-1, 3)
        keys = np.unique(np.floor(pts / (self.res * self.voxel_size)).astype(np.int32), axis=0)
        return o3c.Tensor(keys)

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
        hm = self.vbg.hashmap()
        if hm.size() + blocks.shape[0] > hm.capacity():
            self._grow(2 * (hm.size() + blocks.shape[0]))
        if weight is None:
            self.vbg.integrate(blocks, img, Kt, Et, 1.0, self.depth_max, self.trunc_voxels)
            return
        hm = self.vbg.hashmap()
        hm.activate(blocks)
        buf, _ = hm.find(blocks)
        # attribute buffers may move when the hash map grows: take views after activation
        r3 = self.res ** 3
        tsdf = self.vbg.attribute("tsdf").numpy().reshape(-1, r3)
        wsum = self.vbg.attribute("weight").numpy().reshape(-1, r3)
        keys = blocks.numpy().astype(np.float32)
        bidx = buf.numpy().astype(np.int64)
        h, w = depth.shape
        P = (np.asarray(K, float) @ cam_T_world[:3]).astype(np.float32)  # 3x4 projection
        A = P[:, :3]
        borig = (keys * np.float32(self.res * self.voxel_size)) @ A.T + P[:, 3]  # (M, 3)
        loc = self._local @ A.T  # (r^3, 3) in-block offsets, projected
        # padded images: a one-pixel border absorbs every out-of-frame projection; pixels
        # without depth read as far behind the camera, so their sdf fails the truncation test
        dpad = np.full((h + 2, w + 2), NO_DEPTH, np.float32)
        dpad[1:-1, 1:-1] = np.where(depth > 0, depth, NO_DEPTH)
        wpad = np.zeros((h + 2, w + 2), np.float32)
        wpad[1:-1, 1:-1] = np.maximum(weight, np.float32(1e-12))
        if self.threads != nb.get_num_threads():
            nb.set_num_threads(self.threads)
        _weighted_update(dpad.ravel(), wpad.ravel(), w, h, borig, loc, bidx, tsdf, wsum,
                         np.float32(self.trunc), np.float32(1.0 / self.trunc))

    # results ----------------------------------------------------------------------------
    @property
    def n_blocks(self) -> int:
        return int(self.vbg.hashmap().size())

    def n_observed_voxels(self) -> int:
        """Voxels with a positive accumulated weight."""
        buf = self.vbg.hashmap().active_buf_indices().numpy().astype(np.int64)
        wt = self.vbg.attribute("weight").numpy().reshape(-1, self.res ** 3)
        return sum(int(np.count_nonzero(wt[buf[c:c + BLOCK_CHUNK]] > 0))
                   for c in range(0, len(buf), BLOCK_CHUNK))

    def behind_surface(self, min_weight: float) -> np.ndarray:
        """Positions (N, 3) of observed voxels behind a surface (tsdf < 0, weight >= min)."""
        if self.n_blocks == 0:
            return np.zeros((0, 3))
        hm = self.vbg.hashmap()
        buf = hm.active_buf_indices().numpy().astype(np.int64)
        key_all = hm.key_tensor().numpy()
        r3 = self.res ** 3
        tsdf_all = self.vbg.attribute("tsdf").numpy().reshape(-1, r3)
        wt_all = self.vbg.attribute("weight").numpy().reshape(-1, r3)
        out = []
        for c in range(0, len(buf), BLOCK_CHUNK):  # (copies of the grid bounded in size)
            sel = buf[c:c + BLOCK_CHUNK]
            b, v = np.nonzero((tsdf_all[sel] < 0) & (wt_all[sel] >= max(min_weight, 1e-12)))
            out.append(key_all[sel[b]].astype(np.float64) * (self.res * self.voxel_size)
                       + self._local[v].astype(np.float64))
        return np.concatenate(out) if out else np.zeros((0, 3))

    def _block_table(self):
        """(buffer rows of the active blocks, their keys, buffer rows of their 27
        neighbours (-1 = none), tsdf and weight as flat float32 arrays)."""
        hm = self.vbg.hashmap()
        buf = hm.active_buf_indices().numpy().astype(np.int64)
        keys = hm.key_tensor().numpy()[buf]
        nbr = _block_neighbours(keys)
        nbr = np.where(nbr >= 0, buf[np.maximum(nbr, 0)], -1)
        return (buf, keys, nbr, self.vbg.attribute("tsdf").numpy().reshape(-1),
                self.vbg.attribute("weight").numpy().reshape(-1))

    def weak_points(self, min_weight: float) -> np.ndarray:
        """:meth:`zero_crossings` at ``min_weight`` and :meth:`behind_surface` together (the
        same points, block by block, in one compiled pass without Open3D's extraction)."""
        if self.n_blocks == 0:
            return np.zeros((0, 3))
        buf, keys, nbr, flat, wflat = self._block_table()
        r3 = self.res ** 3
        args = (buf, keys, np.ascontiguousarray(nbr[:, [14, 16, 22]]), flat.reshape(-1, r3),
                wflat.reshape(-1, r3), self.res, np.float32(self.voxel_size),
                np.float32(min_weight), np.float32(max(min_weight, 1e-12)),
                float(self.res * self.voxel_size), self._local, self._coords)
        counts = np.zeros(len(buf), np.int64)
        _weak_scan(*args, counts, np.zeros((0, 3)), False)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        out = np.empty((int(counts.sum()), 3))
        _weak_scan(*args, start, out, True)
        return out

    def surface_points(self, weight_threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """``extract_point_cloud(weight_threshold)``'s float32 points and normals (N, 3), the
        same values bit for bit, in block order, from one compiled pass."""
        if self.n_blocks == 0:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)
        _, keys, nbr, flat, wflat = self._block_table()
        args = (keys, nbr, flat, wflat, self.res, np.float32(self.voxel_size),
                np.float32(weight_threshold), self._coords)
        counts = np.zeros(len(keys), np.int64)
        none = np.zeros((0, 3), np.float32)
        _surface_scan(*args, counts, none, none, False)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        n = int(counts.sum())
        pts, nrm = np.empty((n, 3), np.float32), np.empty((n, 3), np.float32)
        _surface_scan(*args, start, pts, nrm, True)
        return pts, nrm

    def zero_crossings(self, weight_threshold: float) -> np.ndarray:
        """Zero-crossing points (N, 3) in Open3D's order (for order-free uses: marking)."""
        if self.n_blocks == 0:
            return np.zeros((0, 3))
        pc = self.vbg.extract_point_cloud(float(weight_threshold))
        if "positions" not in pc.point:
            return np.zeros((0, 3))
        return pc.point.positions.numpy().astype(np.float64)

    def surface(self, weight_threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """Zero-crossing points (N, 3) and unit normals from the TSDF gradient (outward)."""
        if self.n_blocks == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        pts32, nrm32 = self.surface_points(weight_threshold)
        if len(pts32) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        order = lex_order(*pts32.T, *nrm32.T)  # = canonical_order(pts32, nrm32)
        pts = pts32[order].astype(np.float64)
        nrm = nrm32[order].astype(np.float64)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        return pts, nrm

    def mesh(self, weight_threshold: float) -> o3d.geometry.TriangleMesh:
        """Marching-cubes mesh of the zero level set, triangles wound outward."""
        if self.n_blocks == 0:
            return o3d.geometry.TriangleMesh()
        m = canonical_mesh(self.vbg.extract_triangle_mesh(float(weight_threshold)).to_legacy())
        m.compute_vertex_normals()
        return m

    def save(self, path: str | Path) -> None:
        """Write the grid as ``VoxelBlockGrid.save`` does (the same arrays, in its block order,
        in an uncompressed npz that ``VoxelBlockGrid.load`` reads), with numpy's writer:
        Open3D's writes ~13 MB/s."""
        hm = self.vbg.hashmap()
        buf = hm.active_buf_indices().numpy().astype(np.int64)
        r = self.res
        arrays = {
            f"value_{i:03d}": self.vbg.attribute(name).numpy().reshape(-1, r, r, r, 1)[buf]
            for i, name in enumerate(("tsdf", "weight"))}
        arrays.update({
            "key": hm.key_tensor().numpy()[buf].astype(np.int32),
            "attr_name_weight": np.array([1], np.int32), "attr_name_tsdf": np.array([0], np.int32),
            str(self.device): np.array(0, np.uint8),
            "block_resolution": np.array([r], np.int64),
            "voxel_size": np.array([self.voxel_size], np.float32)})
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
