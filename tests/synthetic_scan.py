"""Test helper: an analytic box scene and depth frames ray-cast from it (independent of `scan`).

Frames are cube-face pinhole cameras (90 degree field of view) at poses on two rings around
the scene, written with :mod:`skyplan.formats.scan` exactly as `skyplan scan` would.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
import open3d.core as o3c

from skyplan.formats.scan import (
    NO_RETURN,
    DepthFrame,
    ScanSet,
    write_depth_png,
    write_scan_index,
)

# solid boxes (min corner, max corner): ground slab, a block, a tower, a roof on one post
BOXES = [
    ((-14.0, -14.0, -1.0), (14.0, 14.0, 0.0)),
    ((-2.5, -1.5, 0.0), (1.5, 1.5, 2.5)),
    ((2.5, 1.0, 0.0), (3.5, 2.0, 3.5)),
    ((-2.0, -4.5, 2.0), (1.0, -2.0, 2.4)),
    ((-0.7, -3.45, 0.0), (-0.3, -3.05, 2.0)),
]


def box_mesh(boxes=BOXES) -> o3d.geometry.TriangleMesh:
    """Union of axis-aligned boxes as one (overlapping) triangle mesh."""
    mesh = o3d.geometry.TriangleMesh()
    for lo, hi in boxes:
        lo, hi = np.asarray(lo), np.asarray(hi)
        b = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
        b.translate(lo)
        mesh += b
    return mesh


def inside_solids(points: np.ndarray, boxes=BOXES, margin: float = 0.0) -> np.ndarray:
    """Mask of points inside any box by more than ``margin``."""
    p = np.asarray(points)
    out = np.zeros(len(p), bool)
    for lo, hi in boxes:
        out |= np.all((p > np.asarray(lo) + margin) & (p < np.asarray(hi) - margin), axis=1)
    return out


def cube_rotations() -> list[np.ndarray]:
    """world_R_cam of six cube faces (OpenCV cameras): 4 horizontal, up, down."""
    def rot(z, x):
        z, x = np.asarray(z, float), np.asarray(x, float)
        return np.stack([x, np.cross(z, x), z], axis=1)
    return [rot((1, 0, 0), (0, -1, 0)), rot((0, 1, 0), (1, 0, 0)),
            rot((-1, 0, 0), (0, 1, 0)), rot((0, -1, 0), (-1, 0, 0)),
            rot((0, 0, 1), (1, 0, 0)), rot((0, 0, -1), (1, 0, 0))]


def ring_positions(radius=6.0, heights=(1.5, 4.0), n=10) -> np.ndarray:
    out = []
    for k, h in enumerate(heights):
        a = np.linspace(0, 2 * np.pi, n, endpoint=False) + k * np.pi / n
        out.append(np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, h)], axis=1))
    return np.concatenate(out)


@dataclass
class Rig:
    res: int = 64
    max_range: float = 15.0
    sigma_per_z2: float = 0.0  # stereo noise sigma_z = k z^2 (k = sigma_d / (f b))
    dropout: float = 0.0
    seed: int = 0
    mark_no_return: bool = True  # write no-return pixels as NO_RETURN (as `skyplan scan`)
    rotations: list = field(default_factory=cube_rotations)

    @property
    def K(self) -> np.ndarray:
        f = c = self.res / 2.0
        return np.array([[f, 0, c], [0, f, c], [0, 0, 1.0]])


def raycaster(mesh: o3d.geometry.TriangleMesh) -> o3d.t.geometry.RaycastingScene:
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return sc


def render_depth(sc, K, T, w, h) -> np.ndarray:
    """Exact z-depth (m, inf = no hit) through pixel centres (u + 0.5, v + 0.5)."""
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    uc, vc = u + 0.5, v + 0.5  # pixel (u, v) covers [u, u+1): its ray through the centre
    dc = np.stack([(uc - K[0, 2]) / K[0, 0], (vc - K[1, 2]) / K[1, 1], np.ones_like(uc)], -1)
    dw = dc.reshape(-1, 3) @ T[:3, :3].T
    rays = np.concatenate([np.broadcast_to(T[:3, 3], dw.shape), dw], 1).astype(np.float32)
    t = sc.cast_rays(o3c.Tensor(rays))["t_hit"].numpy().reshape(h, w)
    return t  # t is in units of dw, whose camera z component is 1: t = z-depth


def write_scan(scan_dir: Path, mesh, positions, rig: Rig = Rig()) -> ScanSet:
    """Render and write a scan (depth PNGs + frames.json) into ``scan_dir``."""
    scan_dir = Path(scan_dir)
    (scan_dir / "depth").mkdir(parents=True, exist_ok=True)
    sc = raycaster(mesh)
    rng = np.random.default_rng(rig.seed)
    frames = []
    K = rig.K
    for p_i, pos in enumerate(positions):
        for R in rig.rotations:
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = pos
            z = render_depth(sc, K, T, rig.res, rig.res)
            no_ret = ~np.isfinite(z) | (z > rig.max_range)
            z[no_ret] = 0.0
            if rig.sigma_per_z2 > 0:
                z = np.where(z > 0, z + rng.normal(size=z.shape) * rig.sigma_per_z2 * z * z, 0.0)
                z[z > rig.max_range] = 0.0
            if rig.dropout > 0:
                drop = rng.random(z.shape) < rig.dropout
                z[drop] = 0.0
                no_ret &= ~drop
            i = len(frames)
            name = f"depth/{i:06d}.png"
            write_depth_png(scan_dir / name, z, no_return=no_ret if rig.mark_no_return else None)
            frames.append(DepthFrame(index=i, depth_file=name, width=rig.res, height=rig.res,
                                     K=K, world_T_cam=T, rig_pose=p_i))
    scan = ScanSet(root=scan_dir, frames=frames, max_depth_m=rig.max_range,
                   no_return_value=NO_RETURN if rig.mark_no_return else None,
                   rig_poses=np.asarray(positions, float))
    write_scan_index(scan)
    return scan


def visible_samples(mesh, scan: ScanSet, n: int = 20000, seed: int = 0, max_range=6.0,
                    max_incidence_deg=70.0):
    """GT surface samples and a mask of those some frame saw (independent ray casting).

    Seen = inside a frame's image, unoccluded, within ``max_range`` (the scanner's best range)
    and at most ``max_incidence_deg`` from the surface normal.
    """
    o3d.utility.random.seed(seed)
    mesh = o3d.geometry.TriangleMesh(mesh)
    mesh.compute_triangle_normals()
    pc = mesh.sample_points_uniformly(n, use_triangle_normal=True)
    pts, nrm = np.asarray(pc.points), np.asarray(pc.normals)
    cos_max = np.cos(np.radians(max_incidence_deg))
    sc = raycaster(mesh)
    seen = np.zeros(len(pts), bool)
    for f in scan.frames:
        T = f.world_T_cam
        pc = (pts - T[:3, 3]) @ T[:3, :3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = f.K[0, 0] * pc[:, 0] / z + f.K[0, 2]
            v = f.K[1, 1] * pc[:, 1] / z + f.K[1, 2]
        inview = (z > 0.05) & (u >= 0) & (u < f.width) & (v >= 0) & (v < f.height)
        d_all = T[:3, 3] - pts
        dist_all = np.linalg.norm(d_all, axis=1)
        inview &= (dist_all <= max_range)
        inview &= np.einsum("ij,ij->i", d_all, nrm) >= cos_max * dist_all
        cand = np.flatnonzero(inview & ~seen)
        if cand.size == 0:
            continue
        d = pts[cand] - T[:3, 3]
        dist = np.linalg.norm(d, axis=1)
        rays = np.concatenate([np.broadcast_to(T[:3, 3], d.shape), d / dist[:, None]], 1)
        t = sc.cast_rays(o3c.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        seen[cand[t >= dist - 0.02]] = True
    return pts, seen


def write_tum_sequence(root: Path, depths, poses, K, scale: float = 5000.0) -> Path:
    """TUM RGB-D layout: depth/<ts>.png, depth.txt, groundtruth.txt (tx ty tz qx qy qz qw)."""
    from PIL import Image
    from scipy.spatial.transform import Rotation

    root = Path(root)
    (root / "depth").mkdir(parents=True)
    h, w = depths[0].shape
    lines, gt = [], []
    for i, (d, T) in enumerate(zip(depths, poses, strict=True)):
        ts = 1000.0 + i / 30.0
        name = f"depth/{ts:.6f}.png"
        Image.fromarray(np.clip(np.rint(d * scale), 0, 65535).astype(np.uint16)).save(root / name)
        lines.append(f"{ts:.6f} {name}")
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        gt.append(f"{ts:.6f} " + " ".join(f"{x:.9f}" for x in (*T[:3, 3], *q)))
    (root / "depth.txt").write_text("# timestamp filename\n" + "\n".join(lines) + "\n")
    (root / "groundtruth.txt").write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(gt)
                                          + "\n")
    intr = root / "intrinsics.json"
    intr.write_text(json.dumps({"width": w, "height": h,
                                "intrinsic_matrix": np.asarray(K).T.ravel().tolist()}))
    return intr


def write_open3d_sequence(root: Path, depths, poses, K, scale: float = 1000.0) -> None:
    """Open3D layout: depth/NNNNN.png, trajectory.log (camera-to-world), intrinsic.json."""
    from PIL import Image

    root = Path(root)
    (root / "depth").mkdir(parents=True)
    h, w = depths[0].shape
    params = []
    for i, (d, T) in enumerate(zip(depths, poses, strict=True)):
        Image.fromarray(np.clip(np.rint(d * scale), 0, 65535).astype(np.uint16)).save(
            root / "depth" / f"{i:05d}.png")
        p = o3d.camera.PinholeCameraParameters()
        p.intrinsic = o3d.camera.PinholeCameraIntrinsic(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        p.extrinsic = np.linalg.inv(T)
        params.append(p)
    traj = o3d.camera.PinholeCameraTrajectory()
    traj.parameters = params
    o3d.io.write_pinhole_camera_trajectory(str(root / "trajectory.log"), traj)
    o3d.io.write_pinhole_camera_intrinsic(str(root / "intrinsic.json"), params[0].intrinsic)
