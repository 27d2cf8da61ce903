"""Benchmark of the photo chain: capture, feature extraction, matching, mapping.

Prints and saves ``benchmarks/results/reconstruct.json``:
- capture throughput (images/s) at ~1 MP (the default scale 1/8 of the 60 MP camera) and at
  the small size the SfM runs use;
- SIFT extraction, matching and mapping throughput (images/s) on the same photos;
- incremental vs global mapping on the same database (same features and matches): time,
  registered fraction, points, reprojection error, camera-centre error after geo-registration;
- peak memory (ru_maxrss).

Scene: the built-in ``sculpture`` when ``skyplan.scenes`` provides it, else the test boxes of
``tests/photo_scene.py``; two camera orbits around it. Usage::

    python benchmarks/reconstruct.py [--images 36] [--sfm-width 600] [--capture-width 1188]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skyplan.config import SkyplanConfig  # noqa: E402
from skyplan.formats.images import read_poses  # noqa: E402
from skyplan.recon import sparse  # noqa: E402
from skyplan.steps import capture, reconstruct  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402
from tests.photo_scene import install_test_scene, orbit_routes  # noqa: E402


def _scene(ws: Workspace) -> tuple[str, tuple[float, float, float], float]:
    """Install a scene; returns (name, orbit target, orbit radius)."""
    try:
        from skyplan.scenes import get_scene, install_scene  # the scan engineer's scenes

        scene = get_scene("sculpture")
        install_scene(ws, scene, seed=3)
        skip = [scene.label_names.index(n) for n in ("ground", "base") if n in scene.label_names]
        v = scene.vertices[np.unique(scene.triangles[~np.isin(scene.labels, skip)])]
        lo, hi = v.min(0), v.max(0)
        c = (lo + hi) / 2
        r = float(np.linalg.norm(hi[:2] - lo[:2])) * 0.5 + 2.5
        return "sculpture", (float(c[0]), float(c[1]), float(c[2])), r
    except (ImportError, KeyError, ValueError):
        install_test_scene(ws)
        return "testboxes", (0.0, 0.0, 0.7), 4.5


def _rings(n: int, r: float, z: float) -> tuple:
    n1 = int(round(n * 0.55))
    return ((n1, r, z + 1.1), (n - n1, r, z + 2.7))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=36)
    ap.add_argument("--sfm-width", type=int, default=600)
    ap.add_argument("--capture-width", type=int, default=1188)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-bench-rec-"))
    out: dict = {"machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, "
                            "2 cores shared with other jobs while measured",
                 "images": args.images, "load_avg_1min_start": round(os.getloadavg()[0], 2)}
    try:
        ws = Workspace(tmp / "ws")
        ws.root.mkdir(parents=True)
        cfg = SkyplanConfig()
        name, target, radius = _scene(ws)
        out["scene"] = name
        orbit_routes(ws, rings=_rings(args.images, radius, target[2]), target=target)
        # capture throughput at ~1 MP
        cfg.capture.scale = args.capture_width / cfg.camera.width_px
        res = capture.run(ws, cfg)
        out["capture_1mp"] = {"width": res.width, "height": res.height,
                              "megapixels": round(res.width * res.height / 1e6, 3),
                              "images_per_s": round(res.images_per_s, 3),
                              "cpu_s_per_image": round(res.cpu_s_per_image, 3)}
        print(f"capture {res.width}x{res.height}: {res.images_per_s:.2f} images/s, "
              f"{res.cpu_s_per_image:.2f} CPU s per image")
        # SfM-sized photos
        cfg.capture.scale = args.sfm_width / cfg.camera.width_px
        res = capture.run(ws, cfg)
        out["capture_sfm"] = {"width": res.width, "height": res.height,
                              "images_per_s": round(res.images_per_s, 3)}
        print(f"capture {res.width}x{res.height}: {res.images_per_s:.2f} images/s")
        planned = {p.image: p.centre for p in read_poses(ws.poses)}
        import pycolmap

        def centre_errors(rec) -> list[float]:
            return [float(np.linalg.norm(rec.images[i].projection_center()
                                         - planned[rec.images[i].name]))
                    for i in rec.reg_image_ids()]

        # full step with incremental mapping: extraction, matching, mapping, registration
        cfg.reconstruct.mapper = "incremental"
        t = time.time()
        r = reconstruct.run(ws, cfg)
        wall = time.time() - t
        rep = r.report
        err = centre_errors(pycolmap.Reconstruction(str(ws.sfm_model)))
        out["steps_images_per_s"] = rep["images_per_s"]
        out["incremental"] = {
            "wall_s_whole_step": round(wall, 2), "timings_s": rep["timings_s"],
            "mapping_s": rep["timings_s"]["mapping_s"], "registered": r.registered,
            "registered_fraction": round(r.registered / r.captured, 3), "points3D": r.points,
            "mean_reprojection_error_px": round(r.mean_reprojection_error_px, 3),
            "mean_keypoints_per_image": round(rep["mean_keypoints_per_image"], 1),
            "centre_error_median_m": round(float(np.median(err)), 4),
            "centre_error_max_m": round(float(np.max(err)), 4), "matching": rep["matching"]}
        print(f"incremental: {r.registered}/{r.captured} registered, {r.points} points, "
              f"mapping {rep['timings_s']['mapping_s']:.1f} s, step {wall:.1f} s")
        # global mapping on a copy of the same database (same features and matches)
        db = tmp / "global.db"
        shutil.copy(ws.sfm_database, db)
        gout = tmp / "global"
        gout.mkdir()
        opts = sparse.colmap_options(cfg, r.captured)
        t = time.time()
        recs = pycolmap.global_mapping(db, ws.images_dir, gout, opts["global"])
        g_map = time.time() - t
        grec = max(recs.values(), key=lambda x: x.num_reg_images())
        positions = {k: v for k, v in planned.items()}
        geo = sparse.georegister(grec, positions, "poses.json", opts["ransac"], cfg)
        err = centre_errors(grec)
        out["global"] = {
            "mapping_s": round(g_map, 3), "registered": grec.num_reg_images(),
            "registered_fraction": round(grec.num_reg_images() / r.captured, 3),
            "points3D": grec.num_points3D(),
            "mean_reprojection_error_px": round(grec.compute_mean_reprojection_error(), 3),
            "georegistered": geo["georegistered"],
            "centre_error_median_m": round(float(np.median(err)), 4),
            "centre_error_max_m": round(float(np.max(err)), 4)}
        print(f"global: {grec.num_reg_images()}/{r.captured} registered, "
              f"{grec.num_points3D()} points, mapping {g_map:.1f} s")
        out["global_vs_incremental_mapping_time"] = round(
            g_map / max(out["incremental"]["mapping_s"], 1e-9), 3)
        out["load_avg_1min_end"] = round(os.getloadavg()[0], 2)
        out["peak_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        dest = ROOT / "benchmarks" / "results" / "reconstruct.json"
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(json.dumps(out, indent=1) + "\n")
        print(json.dumps(out, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
