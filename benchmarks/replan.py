"""Benchmark of incremental replanning (`skyplan viewpoints` after the map changed).

A built-in scene with perfect-knowledge voxels is planned; then a new building (about 10 %
of the scene's visible surface) is added and the voxels are written again (the surface
cloud is re-sampled everywhere, as a new fusion would). On the changed map the step runs
twice, alternately: as a full plan (``--full``) and as an incremental replan of the earlier
plan. Reported: wall and process CPU times (user + sys, which other jobs' load affects far
less) of the step (reading inputs included), min over the repeats and each replan over the
full plan just before it (pairwise: nearly the same load), the 1-minute load averages
around each run, the stages of the runs of least CPU time, the viewpoints.json digests,
the fraction of the earlier views outside the changed region (camera farther than the GSD
range from every changed voxel) that are kept, and the ground-truth coverage (points with
>= k unoccluded views within the range and incidence limits) of both final plans, overall
and on the new building.

    python benchmarks/replan.py [--scene complex|pavilion|rotterdam] [--repeat 2]
                                [--settings coarse|default]

``--settings coarse`` (the default): the coarse test settings (tests.test_viewpoints.COARSE
with the scene's GSD of tests.test_coverage.SCENES; full plans of a few CPU seconds), results
in benchmarks/results/replan.json. ``--settings default``: the stock SkyplanConfig (no test
overrides: 1 mm GSD, 0.1 m surface spacing, 0.25 m occupancy voxels, overlaps 0.8/0.7, 20 000
coverage samples, incidence margin 10 deg), the same perfect-voxel map construction at those
voxel sizes; results in benchmarks/results/replan_default_<scene>.json.

``rotterdam``: the real courtyard block of benchmarks/data/rotterdam_court.json (CityJSON,
78 m x 73 m x 18 m), a 14 m x 10 m x 12 m building added in its courtyard, planned at the
complex scene's settings.

Prints a table and writes benchmarks/results/replan.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "2")

# the new building per scene: (lo, hi) corners in the scene frame
NEW = {"complex": ((22.0, -26.0, 0.0), (32.0, -16.0, 12.0)),
       "pavilion": ((9.0, -2.0, 0.0), (12.0, 2.0, 3.0)),
       "rotterdam": ((0.0, -8.0, 0.0), (14.0, 2.0, 12.0))}
#: a larger new building (``--change large``): about 10 % of the scene's visible surface
LARGE = {"complex": ((22.0, -28.0, 0.0), (34.0, -16.0, 14.0))}
#: scenes read from files (the others are built in)
FILES = {"rotterdam": ROOT / "benchmarks" / "data" / "rotterdam_court.json"}
#: planning settings of scenes without their own in tests.test_coverage.SCENES
SETTINGS_OF = {"rotterdam": "complex"}


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def load1() -> float:
    return round(os.getloadavg()[0], 2)


def timed(fn):
    """``fn()``'s result, wall seconds, process CPU seconds (user + sys) and the 1-minute
    load average before and after."""
    la, c0, t0 = load1(), os.times(), time.perf_counter()
    res = fn()
    t, c1 = time.perf_counter() - t0, os.times()
    cpu = (c1.user - c0.user) + (c1.system - c0.system)
    return res, round(t, 3), round(cpu, 3), (la, load1())


def write_map(ws, name: str, cfg, extra: bool):
    """Perfect voxels of the scene (plus the new building); returns the GT mesh."""
    import tests.voxel_fixtures as vf
    from skyplan.scenes import get_scene, install_scene

    sc = get_scene(FILES.get(name, name))
    mesh = (np.asarray(sc.vertices, float), np.asarray(sc.triangles, np.int32))
    solids, mask = [mesh], sc.visible_mask()
    if extra:
        b = vf.box(*NEW[name])
        solids.append(b)
        mask = np.concatenate([mask, np.ones(len(b[1]), bool)])
    vf.write_perfect_voxels(ws, solids, cfg=cfg, ground_z=0.0, sample_mask=mask)
    install_scene(ws, sc)
    return vf.merge(*solids), mask


def gt_coverage(vs, mesh, mask, cfg, where=None) -> float:
    """Fraction of GT area samples (visible triangles) with >= k valid views."""
    from skyplan.geometry.sampling import sample_mesh_area
    from skyplan.geometry.visibility import observations, raycasting_scene
    from skyplan.steps import viewpoints as vp

    v, t = mesh
    pts, _, nrm, _ = sample_mesh_area(v, t[mask], 20000, 7)
    if where is not None:
        lo, hi = (np.asarray(x) for x in where)
        keep = np.all((pts >= lo - 1e-6) & (pts <= hi + 1e-6), axis=1) & (pts[:, 2] > 1e-6)
        pts, nrm = pts[keep], nrm[keep]
    cams = vs.positions
    yaw = np.array([x.yaw_deg for x in vs.viewpoints])
    pitch = np.array([x.pitch_deg for x in vs.viewpoints])
    obs = observations(cams, yaw, pitch, cfg.camera, pts, nrm,
                       vp.standoff(cfg)["range_limit_m"], cfg.planning.incidence_max_deg,
                       raycasting_scene(v, t), 0.05, geometry=False)
    cnt = np.bincount(obs.sample, minlength=len(pts))
    return float((cnt >= cfg.planning.min_views).mean())


def pairwise(t: dict[str, list[float]]) -> list[float]:
    return [round(b / a, 3) for a, b in zip(t["full"], t["incremental"], strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="complex", choices=sorted(NEW))
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--settings", default="coarse", choices=("coarse", "default"))
    ap.add_argument("--change", default="standard", choices=("standard", "large"),
                    help="the new building: NEW (6-7 %% of the surface) or LARGE (~10 %%)")
    a = ap.parse_args()
    if a.change == "large":
        if a.scene not in LARGE:
            ap.error(f"--change large has no building for {a.scene}: {sorted(LARGE)}")
        NEW[a.scene] = LARGE[a.scene]

    from skyplan.config import SkyplanConfig
    from skyplan.geometry.change import changed_mask
    from skyplan.steps import viewpoints as vp
    from skyplan.workspace import Workspace
    from tests.test_coverage import SCENES
    from tests.test_viewpoints import coarse_cfg

    load_before = uptime()
    tmp = Path(tempfile.mkdtemp(prefix="replan-bench-"))
    if a.settings == "coarse":
        planning = SCENES[SETTINGS_OF.get(a.scene, a.scene)]
        cfg = coarse_cfg(planning=planning)
        settings = {"planning": planning, "viewpoints": "tests.test_viewpoints.COARSE"}
    else:
        cfg = SkyplanConfig()
        settings = {"name": "default (stock SkyplanConfig, no overrides)",
                    "planning": cfg.planning.model_dump(mode="json"),
                    "viewpoints": cfg.viewpoints.model_dump(mode="json")}
    ws = Workspace(tmp / "ws")
    ws.root.mkdir()
    ws.save_config(cfg)
    write_map(ws, a.scene, cfg, extra=False)
    vp.run(ws, cfg)                               # the earlier plan (and the numba warm-up)
    earlier = ws.load_viewpoints()
    old_vm = ws.load_voxel_map()
    print(f"earlier plan: {len(earlier.viewpoints)} views, load {load1()}", flush=True)
    mesh_b, mask_b = write_map(ws, a.scene, cfg, extra=True)
    snap = tmp / "snap"
    shutil.copytree(ws.root, snap)
    modes = ("full", "incremental")
    times = {m: [] for m in modes}
    cpus = {m: [] for m in modes}
    loads = {m: [] for m in modes}
    digests = {m: set() for m in modes}
    results, stages = {}, {m: [] for m in modes}
    for _ in range(a.repeat):
        for mode in modes:
            w = Workspace(tmp / mode)
            shutil.rmtree(w.root, ignore_errors=True)
            shutil.copytree(snap, w.root)
            res, t, cpu, la = timed(lambda w=w, mode=mode: vp.run(w, cfg, full=mode == "full"))
            times[mode].append(t)
            cpus[mode].append(cpu)
            loads[mode].append(la)
            digests[mode].add(hashlib.sha256(w.viewpoints.read_bytes()).hexdigest())
            results[mode] = (w, res)
            stages[mode].append(res.stats["timings_s"])
            print(f"{mode}: wall {t:.2f} s, cpu {cpu:.2f} s, load {la[0]} -> {la[1]}, "
                  f"stages {res.stats['timings_s']}", flush=True)
    load_after = uptime()

    vm = ws.load_voxel_map()
    chg = vm.centers(np.argwhere(changed_mask(old_vm, vm, cfg.viewpoints.change_tolerance_voxels)))
    from scipy.spatial import cKDTree

    reach = vp.standoff(cfg)["range_limit_m"]
    dist, _ = cKDTree(chg).query(earlier.positions)
    outside = {v.id for v, d in zip(earlier.viewpoints, dist, strict=True) if d > reach}
    w_inc, r_inc = results["incremental"]
    w_full, r_full = results["full"]
    before = {v.id: v for v in earlier.viewpoints}
    after = w_inc.load_viewpoints().by_id()
    kept_out = sum(1 for i in outside if i in after and after[i] == before[i])
    d = r_inc.stats["replan"]
    v, t = mesh_b
    tri = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    dx, dy, dz = np.subtract(NEW[a.scene][1], NEW[a.scene][0])
    new_area = 2 * (dx + dy) * dz + dx * dy                 # walls and roof
    out = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "load_before": load_before, "load_after": load_after,
        "scene": a.scene, "new_building": NEW[a.scene], "change": a.change,
        "settings": settings,
        "earlier_views": len(earlier.viewpoints),
        "changed_voxels": int(len(chg)),
        "replanned_surface_frac": d["replanned_frac"],
        "new_area_frac_of_scene": round(float(new_area / tri[mask_b].sum()), 4),
        "full_s": times["full"], "incremental_s": times["incremental"],
        "full_cpu_s": cpus["full"], "incremental_cpu_s": cpus["incremental"],
        "load1_before_after": loads,
        "ratio_min": round(min(times["incremental"]) / min(times["full"]), 3),
        "ratio_cpu_min": round(min(cpus["incremental"]) / min(cpus["full"]), 3),
        # each replan against the full plan run just before it (nearly the same load)
        "ratio_wall_pairwise": pairwise(times), "ratio_cpu_pairwise": pairwise(cpus),
        "ratio_cpu_pairwise_median": float(np.median(pairwise(cpus))),
        "viewpoints_sha256": {m: sorted(d) for m, d in digests.items()},
        # the stages of each mode's run of least CPU time
        "incremental_stage_s": stages["incremental"][int(np.argmin(cpus["incremental"]))],
        "full_stage_s": stages["full"][int(np.argmin(cpus["full"]))],
        "roadmap_edges_reused": r_inc.stats["roadmap_edges_reused"],
        "diff": {k: v for k, v in d.items() if not k.endswith("_ids")},
        "views_outside_changed_region": len(outside),
        "kept_outside_frac": round(kept_out / max(len(outside), 1), 4),
        "final_views": {"incremental": len(after),
                        "full": len(w_full.load_viewpoints().viewpoints)},
        "gt_coverage_ge_k": {
            "earlier_plan": round(gt_coverage(earlier, mesh_b, mask_b, cfg), 4),
            "incremental": round(gt_coverage(w_inc.load_viewpoints(), mesh_b, mask_b, cfg), 4),
            "full": round(gt_coverage(w_full.load_viewpoints(), mesh_b, mask_b, cfg), 4)},
        "gt_coverage_ge_k_new_building": {
            "earlier_plan": round(gt_coverage(earlier, mesh_b, mask_b, cfg, NEW[a.scene]), 4),
            "incremental": round(gt_coverage(w_inc.load_viewpoints(), mesh_b, mask_b, cfg,
                                             NEW[a.scene]), 4),
            "full": round(gt_coverage(w_full.load_viewpoints(), mesh_b, mask_b, cfg,
                                      NEW[a.scene]), 4)},
    }
    shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(out, indent=1))
    res_dir = ROOT / "benchmarks" / "results"
    res_dir.mkdir(exist_ok=True)
    if a.settings == "default":
        large = "_large" if a.change == "large" else ""
        path = res_dir / f"replan_default_{a.scene}{large}.json"
        path.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
        return
    path = res_dir / "replan.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    old[a.scene] = out
    path.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
