"""Benchmark `skyplan explore` against today's `skyplan scan` on the built-in scenes and an
imported mesh: observed surface (GT samples within 2 TSDF voxels of the fused mesh), flight
length, makespan in batteries, clearance to the ground truth, coverage over time.

Usage: python benchmarks/explore.py [--res 64] [--drones 2|4]
       [--scenes pavilion,complex,sculpture,data/samples/gabled_house.obj]
Writes benchmarks/results/explore.json.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skyplan.formats.exploration import read_exploration  # noqa: E402
from skyplan.scenes import get_scene  # noqa: E402
from skyplan.steps import explore, fuse, init, scan  # noqa: E402
from skyplan.steps.explore import block_of  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"planning": {"voxel_size_m": 0.25, "occupancy_voxel_m": 0.5},
            "fuse": {"no_return_carve_m": 8.0, "surface_range_m": 6.0}}


def gt_samples(scene, n: int = 20000):
    """Area-uniform samples of the scene's visible surface (seeded)."""
    import open3d as o3d

    keep = scene.visible_mask()
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(scene.vertices),
                                  o3d.utility.Vector3iVector(scene.triangles[keep]))
    o3d.utility.random.seed(1)
    return np.asarray(m.sample_points_uniformly(n).points)


def observed(ws: Workspace, pts: np.ndarray, tol: float) -> np.ndarray:
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(ws.voxel_mesh))
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    d = rc.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    return d <= tol


def path_clearance(scene, paths) -> float:
    """Least ground-truth distance along the flown polylines (5 cm steps), take-off and
    landing columns (first and last segment) left out."""
    from skyplan.geometry.raycast import DepthRenderer

    geo = DepthRenderer(scene.vertices, scene.triangles)
    best = np.inf
    for p in paths:
        p = p[1:-1]
        seg = np.diff(p, axis=0)
        n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / 0.05).astype(int))
        pts = np.concatenate([p[i] + seg[i] * np.linspace(0, 1, k, endpoint=False)[:, None]
                              for i, k in enumerate(n)] + [p[-1:]])
        best = min(best, float(geo.distance(pts).min()))
    return best


def load() -> str:
    return "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


@contextlib.contextmanager
def progress_printer(name: str, every: int = 10):
    """Print legs flown, wall time and load every ``every`` legs while the fleet explores."""
    t0 = time.perf_counter()

    def report(legs: int) -> None:
        if legs % every == 0:
            print(f"  {name}: {legs} legs, {time.perf_counter() - t0:.0f} s, {load()}",
                  flush=True)

    plain = explore.explore
    explore.explore = functools.partial(plain, progress=report)
    try:
        yield
    finally:
        explore.explore = plain


def corner_fleet(cfg, scene, n: int):
    """``n`` drones (2 or 4) with airports at the structure's corners, 8 m out: init's two
    south corners, then the two north ones."""
    from skyplan.config.core import FleetConfig, FleetDrone
    from skyplan.steps.init import AIRPORT_MARGIN_M

    (x0, y0, _), (x1, _, _) = (d.airport for d in cfg.fleet.drones[:2])
    yn = float(scene.object_bounds()[1][1]) + AIRPORT_MARGIN_M
    spots = [(x0, y0), (x1, y0), (x1, yn), (x0, yn)][:n]
    return FleetConfig(drones=[FleetDrone(id="ABCD"[i], airport=(round(x, 2), round(y, 2), 0.0))
                               for i, (x, y) in enumerate(spots)])


def one(name: str, res: int, tmp: Path, drones: int = 2) -> dict:
    cfg_file = tmp / "cfg.yaml"
    over = dict(SETTINGS, scanner={"face_resolution_px": res})
    cfg_file.write_text(yaml.safe_dump(over))
    row: dict = {"load_before": load()}
    scene = get_scene(name if name in ("pavilion", "complex", "sculpture") else ROOT / name)
    pts = gt_samples(scene)
    for mode in ("scan", "explore"):
        ws = Workspace(tmp / mode)
        init.run(ws.root, cfg_file, scene=scene.source if scene.source != "builtin" else name)
        cfg = ws.load_config()
        if drones != 2:
            ws.save_config(cfg.model_copy(update={"fleet": corner_fleet(cfg, scene, drones)}))
            cfg = ws.load_config()
        t0 = time.perf_counter()
        if mode == "scan":
            r = scan.run(ws, cfg)
            length = r.path_length_m
            extra = {"poses": r.poses}
        else:
            with progress_printer(name):
                r = explore.run(ws, cfg)
            length = r.length_m
            rec = read_exploration(ws.exploration)
            extra = {"senses": r.senses, "legs": r.legs, "makespan_s": r.makespan_s,
                     "makespan_batteries": r.makespan_batteries,
                     "drones": {d["id"]: {k: d[k] for k in ("length_m", "duration_s",
                                                             "batteries", "senses", "tasks",
                                                             "stop")}
                                for d in rec["drones"]},
                     "battery_usable_s": cfg.drone.endurance_s * (1 - cfg.drone.reserve_frac),
                     "min_clearance_m": round(path_clearance(scene,
                                                             [d["path"] for d in rec["drones"]]),
                                              3),
                     "timeline": [{k: e[k] for k in ("elapsed_s", "fleet_length_m",
                                                     "observed_surface_m2",
                                                     "unknown_fraction")}
                                  for e in rec["timeline"]]}
        wall = time.perf_counter() - t0
        fuse.run(ws, cfg, progress=False)
        lo, hi = block_of(cfg, scene.object_bounds())
        inb = np.all((pts >= lo) & (pts <= hi), axis=1)
        seen = observed(ws, pts, 2 * cfg.planning.voxel_size_m)
        row[mode] = {"length_m": round(length, 1), "wall_s": round(wall, 1),
                     "frames": r.frames, "observed_all": round(float(seen.mean()), 4),
                     "observed_block": round(float(seen[inb].mean()), 4), **extra}
    row["surface_ratio_block"] = round(row["explore"]["observed_block"] /
                                       max(row["scan"]["observed_block"], 1e-9), 4)
    row["surface_ratio_all"] = round(row["explore"]["observed_all"] /
                                     max(row["scan"]["observed_all"], 1e-9), 4)
    row["length_ratio"] = round(row["explore"]["length_m"] / row["scan"]["length_m"], 4)
    row["load_after"] = load()
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes",
                    default="pavilion,complex,sculpture,data/samples/gabled_house.obj")
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--drones", type=int, default=2, choices=(2, 4),
                    help="fleet size (4: airports at the four corners)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "explore.json"))
    args = ap.parse_args()
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "python": platform.python_version()}, "face_resolution_px": args.res,
           "settings": SETTINGS, "drones": args.drones, "scenes": {}}
    for name in args.scenes.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            row = one(name, args.res, Path(tmp), args.drones)
        out["scenes"][name] = row
        brief = {k: v for k, v in row.items() if k not in ("scan", "explore")}
        brief.update({f"{m}_{k}": row[m][k] for m in ("scan", "explore")
                      for k in ("length_m", "observed_block", "wall_s")})
        brief["makespan_batteries"] = row["explore"]["makespan_batteries"]
        brief["min_clearance_m"] = row["explore"]["min_clearance_m"]
        print(name, json.dumps(brief), flush=True)
    dst = Path(args.out)
    dst.parent.mkdir(exist_ok=True)
    dst.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
