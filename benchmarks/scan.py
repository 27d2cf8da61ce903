"""Benchmark `skyplan scan`: poses/s, frames/s, rays/s and peak memory on the built-in scenes,
against a bare Open3D ray-casting loop over the same rays in the same run.

Usage: python benchmarks/scan.py [--scenes pavilion,complex,sculpture] [--res 128]
Writes benchmarks/results/scan.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skyplan.config import SkyplanConfig  # noqa: E402
from skyplan.formats.scan import read_scan  # noqa: E402
from skyplan.scenes import get_scene, install_scene  # noqa: E402
from skyplan.steps import scan  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def bare_loop(scene, frames) -> float:
    """Seconds for Open3D alone (its own pinhole ray generation + cast) on the same frames."""
    import open3d as o3d

    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                     o3d.core.Tensor(scene.triangles.astype(np.uint32)))
    f0 = frames[0]
    K = o3d.core.Tensor(f0.K)
    t0 = time.perf_counter()
    for f in frames:
        rays = rc.create_rays_pinhole(K, o3d.core.Tensor(np.linalg.inv(f.world_T_cam)),
                                      f0.width, f0.height)
        rc.cast_rays(rays)["t_hit"].numpy()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default="pavilion,complex,sculpture")
    ap.add_argument("--res", type=int, default=128)
    args = ap.parse_args()
    out = {"machine": {"platform": platform.platform(), "processor": platform.machine(),
                       "python": platform.python_version()}, "face_resolution_px": args.res,
           "scenes": {}}
    for name in args.scenes.split(","):
        cfg = SkyplanConfig()
        cfg.scanner.face_resolution_px = args.res
        with tempfile.TemporaryDirectory() as tmp:
            ws = Workspace(Path(tmp) / "ws")
            ws.root.mkdir()
            ws.save_config(cfg)
            scene = get_scene(name)
            install_scene(ws, scene, 0)
            t0 = time.perf_counter()
            res = scan.run(ws, cfg)
            wall = time.perf_counter() - t0
            frames = read_scan(ws.scan_dir).frames
            bare = bare_loop(scene, frames)
        rays = res.frames * args.res**2
        row = {"triangles": int(len(scene.triangles)), "poses": res.poses, "frames": res.frames,
               "wall_s": round(wall, 3), "poses_per_s": round(res.poses / wall, 2),
               "frames_per_s": round(res.frames / wall, 1),
               "mrays_per_s": round(rays / wall / 1e6, 3),
               "bare_raycast_s": round(bare, 3),
               "bare_mrays_per_s": round(rays / bare / 1e6, 3),
               "ratio_vs_bare": round(bare / wall, 3),
               "valid_fraction": round(res.valid_fraction, 4),
               "min_clearance_m": round(res.min_clearance_m, 3)}
        out["scenes"][name] = row
        print(name, json.dumps(row))
    out["peak_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    print("peak RSS MiB", out["peak_rss_mib"])
    dst = Path(__file__).resolve().parent / "results" / "scan.json"
    dst.parent.mkdir(exist_ok=True)
    dst.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
