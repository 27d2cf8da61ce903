"""`skyplan scan`: the simulated scanning ball (paper §3.1).

Flies the exploration path of :mod:`skyplan.geometry.explore` around the ground-truth scene
and, at each pose, renders the rig's spherical depth as six 90-degree pinhole cube faces by
CPU ray casting (z-depth), applies the stereo noise model, range limits and dropouts — or,
with ``scanner.depth: stereo``, renders and matches each binocular pair
(:mod:`skyplan.geometry.stereo`), and writes the frames to ``WS/scan/`` in one atomic swap.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.scan import NO_RETURN, DepthFrame, ScanSet, write_depth_png, write_scan_index
from skyplan.geometry import stereo
from skyplan.geometry.explore import ExplorationPath, estimate_poses, plan_path
from skyplan.geometry.raycast import CUBE_FACES, DepthRenderer, cube_face_K, cube_face_poses
from skyplan.pipeline import record
from skyplan.resources import check_scan
from skyplan.sites import check_one_workspace
from skyplan.ui import track
from skyplan.workspace import Workspace, atomic_dir


@dataclass
class ScanResult:
    poses: int
    frames: int
    valid_fraction: float
    no_return_fraction: float
    path_length_m: float
    min_clearance_m: float
    kinds: dict[str, int] = field(default_factory=dict)


def exploration_path(renderer: DepthRenderer, lo: np.ndarray, hi: np.ndarray,
                     cfg: SkyplanConfig) -> ExplorationPath:
    """The safe exploration path, with spacing widened until it fits ``scan.max_poses``."""
    est = estimate_poses(lo, hi, cfg, 1.0)
    scale = max(1.0, float(np.sqrt(est / cfg.scan.max_poses)))
    for _ in range(12):
        path = plan_path(renderer, lo, hi, cfg, spacing_scale=scale)
        n = int(path.render.sum())
        if n <= cfg.scan.max_poses:
            return path
        scale *= max(1.1, float(np.sqrt(n / cfg.scan.max_poses)))
    return path


def run(ws: Workspace, cfg: SkyplanConfig | None = None) -> ScanResult:
    """Scan the workspace's ground-truth scene into ``WS/scan/``."""
    from skyplan.scenes import load_scene

    started = time.time()
    cfg = cfg or ws.load_config()
    scene = load_scene(ws)
    lo, hi = scene.object_bounds()
    check_one_workspace(lo, hi, cfg, str(ws.gt_mesh))
    check_scan(cfg, lo, hi, estimate_poses(lo, hi, cfg, 1.0), str(ws.gt_mesh))
    renderer = DepthRenderer(scene.vertices, scene.triangles)
    measure = stereo.depth_sensor(scene, cfg.scanner)
    path = exploration_path(renderer, lo, hi, cfg)
    res = cfg.scanner.face_resolution_px
    K = cube_face_K(res)
    frames: list[DepthFrame] = []
    n_valid = n_free = 0
    poses = path.render_index
    with atomic_dir(ws.scan_dir) as tmp:
        (tmp / "depth").mkdir()
        for i in track(poses, "scanning", total=len(poses)):
            T = cube_face_poses(path.positions[i], path.headings[i])
            z, _ = renderer.render(K, T, res, res)
            rng = np.random.default_rng([cfg.seed, int(i)])
            depth, no_ret = measure(T, z, rng)
            n_valid += int((depth > 0).sum())
            n_free += int(no_ret.sum())
            for k in range(len(CUBE_FACES)):
                idx = len(frames)
                name = f"depth/{idx:06d}.png"
                write_depth_png(tmp / name, depth[k], 1000.0, no_return=no_ret[k])
                frames.append(DepthFrame(index=idx, depth_file=name, width=res, height=res,
                                         K=K, world_T_cam=T[k], rig_pose=int(i)))
        if n_valid == 0:
            raise InputError("the scan saw no surface at all (zero valid pixels in every frame)",
                             str(ws.gt_mesh), "check the scene's size and scanner ranges")
        write_scan_index(ScanSet(root=tmp, frames=frames, depth_scale=1000.0,
                                 max_depth_m=cfg.scanner.max_range_m, no_return_value=NO_RETURN,
                                 rig_poses=path.positions))
    total = len(frames) * res * res
    kinds = Counter(k for k, r in zip(path.kind, path.render, strict=True) if r)
    result = ScanResult(poses=len(poses), frames=len(frames), valid_fraction=n_valid / total,
                        no_return_fraction=n_free / total, path_length_m=path.length_m,
                        min_clearance_m=path.min_clearance_m, kinds=dict(kinds))
    record(ws, "scan", cfg, started,
           extra={"poses": result.poses, "frames": result.frames,
                             "valid_fraction": round(result.valid_fraction, 4),
                             "min_clearance_m": round(result.min_clearance_m, 3),
                             "path_length_m": round(float(result.path_length_m), 2)})
    return result
