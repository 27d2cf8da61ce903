"""Fused-map accuracy with `scanner.depth: model` vs `stereo` (rendered pairs matched by SGBM).

Both runs fly the same short `scan` path around the sculpture and fuse depths within the
paper's best range (0.5-6 m); the rig's stereo focal length is set to the matcher's (so the
noise model and the matcher describe the same cameras). Accuracy: distance of every fused
surface point to the ground truth; completeness: GT samples within 2 TSDF voxels of the fused
mesh.

Usage: python benchmarks/stereo.py [--scene sculpture] [--res 32] [--focal 192]
Writes benchmarks/results/stereo.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.explore import gt_samples, observed  # noqa: E402
from skyplan.geometry.raycast import DepthRenderer  # noqa: E402
from skyplan.scenes import get_scene  # noqa: E402
from skyplan.steps import fuse, init, scan  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="sculpture")
    ap.add_argument("--res", type=int, default=32)
    ap.add_argument("--focal", type=float, default=192.0, help="stereo focal length (px)")
    args = ap.parse_args()
    scene = get_scene(args.scene)
    geo = DepthRenderer(scene.vertices, scene.triangles)
    pts = gt_samples(scene)
    out = {"scene": args.scene, "face_resolution_px": args.res, "stereo_focal_px": args.focal,
           "load_before": "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()), "runs": {}}
    for mode in ("model", "stereo"):
        settings = {
            "planning": {"voxel_size_m": 0.05, "occupancy_voxel_m": 0.5},
            "scanner": {"face_resolution_px": args.res, "depth": mode,
                        "fisheye_image_px": int(round(args.focal * np.radians(220.0)))},
            "scan": {"spacing_m": 4.0, "ring_step_m": 2.5, "outer_rings": 0,
                     "overhead": False, "standoff_m": 3.0},
            "fuse": {"surface_range_m": 6.0, "no_return_carve_m": 6.0}}
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "c.yaml").write_text(yaml.safe_dump(settings))
            ws = Workspace(Path(tmp) / "ws")
            init.run(ws.root, Path(tmp) / "c.yaml", scene=args.scene)
            t0 = time.perf_counter()
            r = scan.run(ws)
            wall = time.perf_counter() - t0
            fuse.run(ws, progress=False)
            import open3d as o3d

            sp = np.asarray(o3d.io.read_point_cloud(str(ws.surface)).points)
            d = geo.distance(sp)
            seen = observed(ws, pts, 2 * 0.05)
        row = {"poses": r.poses, "frames": r.frames, "valid_fraction": round(r.valid_fraction, 4),
               "scan_wall_s": round(wall, 1), "surface_points": int(len(sp)),
               "accuracy_mean_m": round(float(d.mean()), 4),
               "accuracy_median_m": round(float(np.median(d)), 4),
               "accuracy_p90_m": round(float(np.quantile(d, 0.9)), 4),
               "completeness": round(float(seen.mean()), 4)}
        out["runs"][mode] = row
        print(mode, json.dumps(row), flush=True)
    m, s = out["runs"]["model"], out["runs"]["stereo"]
    out["stereo_over_model_mean"] = round(s["accuracy_mean_m"] / m["accuracy_mean_m"], 3)
    out["load_after"] = "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    print("stereo / model mean error", out["stereo_over_model_mean"], out["load_after"])
    dst = Path(__file__).resolve().parent / "results" / "stereo.json"
    dst.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
