"""Benchmark `skyplan export-missions`: files per second and waypoints per second per format.

Synthetic plan: 4 drones x 5 sorties x 500 waypoints (10 000 waypoints, 80 % viewpoints).
Baseline measured in the same run: the ENU -> WGS84 conversion point by point (one pymap3d
call per waypoint) against the vectorised conversion the exporter uses.
Prints and writes benchmarks/results/export_missions.json.
"""

from __future__ import annotations

import json
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pymap3d

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skyplan.config import SkyplanConfig  # noqa: E402
from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint, write_routes  # noqa: E402
from skyplan.missions import EXTENSIONS, WRITERS, geojson, kml  # noqa: E402
from skyplan.missions.geodesy import GeoFrame  # noqa: E402
from skyplan.missions.plan import build_plans  # noqa: E402
from skyplan.steps import export_missions  # noqa: E402
from skyplan.verdict import write_validation  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def make_routes(n_drones=4, n_sorties=5, n_wp=500, seed=0) -> Routes:
    rng = np.random.default_rng(seed)
    drones = []
    vp = 0
    for d in range(n_drones):
        air = (-60.0 + 40.0 * d, -40.0, 0.0)
        sorties = []
        for _ in range(n_sorties):
            pts = rng.uniform([-50, -50, 5], [50, 50, 60], size=(n_wp, 3))
            wps = [Waypoint(air, None, 0.0, 0.0)]
            for p in pts:
                is_vp = rng.random() < 0.8
                wps.append(Waypoint(tuple(p), vp if is_vp else None,
                                    float(rng.uniform(0, 360)), float(rng.uniform(-90, 30))))
                vp += int(is_vp)
            wps.append(Waypoint(air, None, 0.0, 0.0))
            sorties.append(Sortie(wps, 1000.0, 600.0))
        drones.append(DroneRoute(f"D{d}", air, sorties))
    return Routes(drones)


def main() -> None:
    routes = make_routes()
    n_wp = sum(len(s.waypoints) for d in routes.drones for s in d.sorties)
    cfg = SkyplanConfig()
    out: dict = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                 "python": platform.python_version(), "waypoints": n_wp, "formats": {}}
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(Path(tmp) / "ws")
        ws.root.mkdir()
        ws.save_config(cfg)
        write_routes(ws.routes, routes)
        write_validation(ws, cfg, routes, [])
        frame = GeoFrame(cfg.geo)
        writers = {**WRITERS,
                   "kml": lambda plan, _cfg, path: kml.write([plan], path, plan.title),
                   "geojson": lambda plan, _cfg, path: geojson.write([plan], path)}
        for fmt in cfg.export.formats:  # plan building + writing only, per format
            t0 = time.perf_counter()
            plans = build_plans(routes, cfg, fmt, frame)
            for plan in plans:
                writers[fmt](plan, cfg.export, Path(tmp) / f"{plan.name}{EXTENSIONS[fmt]}")
            dt = time.perf_counter() - t0
            out["formats"][fmt] = {"seconds": round(dt, 3), "files": len(plans),
                                   "waypoints_per_s": round(n_wp / dt)}
        t0 = time.perf_counter()
        res = export_missions.run(ws, cfg)  # the whole step: checks, six formats, overview
        out["step_all_formats_s"] = round(time.perf_counter() - t0, 3)
        out["step_files"] = len(res.files)
    # baseline: per-point geodesy vs the vectorised conversion
    enu = np.array([w.position for d in routes.drones for s in d.sorties for w in s.waypoints])
    frame = GeoFrame(cfg.geo)
    g = cfg.geo
    t0 = time.perf_counter()
    frame.to_geodetic(enu)
    vec = time.perf_counter() - t0
    t0 = time.perf_counter()
    for e, n, u in enu:
        pymap3d.enu2geodetic(e, n, u, g.lat_deg, g.lon_deg, g.height_m)
    loop = time.perf_counter() - t0
    out["geodesy"] = {"vectorised_s": round(vec, 4), "per_point_s": round(loop, 4),
                      "speedup": round(loop / vec, 1)}
    out["peak_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    print(json.dumps(out, indent=1))
    dst = ROOT / "benchmarks" / "results" / "export_missions.json"
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
