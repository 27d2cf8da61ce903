"""Benchmark of `skyplan viewpoints`: throughput, memory, stage split, view count vs bound.

Part A (throughput): synthetic box cities whose fused surface gives 10k ... 1M samples
(1 m sample spacing, a dense cloud at 1/3 m, analytic occupancy). Each size runs in its
own process (peak RSS per size), with the paper's tangent method and, as the baseline in
the same run, the TSDF-normal method. Part B (quality): tangent vs normal on the built-in
scenes with perfect-knowledge voxels: GT coverage, reconstructability, direction error.

    python benchmarks/viewpoints.py [--max-samples 1000000] [--skip-scenes]
    python benchmarks/viewpoints.py --scenes sculpture --variants base,far --skip-sizes \
        --out viewpoints_variants.json   (part B on named selection variants: VARIANTS)

Prints a table and writes benchmarks/results/viewpoints.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "2")


def box_city(n_samples: int, spacing: float = 1.0, seed: int = 0):
    """Boxes on a ground square with about ``n_samples`` * spacing² of exposed surface."""
    from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN, VoxelMap, esdf_from_state
    from skyplan.geometry.sampling import sample_mesh_area
    from tests.voxel_fixtures import box, ground, merge

    rng = np.random.default_rng(seed)
    # one block: 20 m pitch, a box of 10-14 m side and 6-14 m height -> ~ 900 m² per block
    blocks = max(1, int(round(np.sqrt(n_samples * spacing**2 / 900.0))))
    half = blocks * 10.0 + 10.0
    boxes = []
    for i in range(blocks):
        for j in range(blocks):
            cx, cy = -half + 20.0 + 20.0 * i, -half + 20.0 + 20.0 * j
            a, b = rng.uniform(5, 7, 2)
            boxes.append(((cx - a, cy - b, 0.0), (cx + a, cy + b, rng.uniform(6, 14))))
    mesh = merge(*[box(lo, hi) for lo, hi in boxes], ground(half))
    v, t = mesh
    area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]),
                                axis=1).sum()
    dense, _, nrm, _ = sample_mesh_area(v, t, int(area / (spacing / 3) ** 2), seed)
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    # hidden: box bottoms and ground under boxes
    inside = np.zeros(len(dense), bool)
    for k in range(len(boxes)):
        m = np.all((dense[:, :2] > lo[k, :2] - 1e-6) & (dense[:, :2] < hi[k, :2] + 1e-6), 1)
        inside |= m & (dense[:, 2] < 1e-6)
    dense, nrm = dense[~inside], nrm[~inside]
    vox = 1.0
    glo = np.array([-half - 12, -half - 12, -2.0])
    shape = np.ceil((np.array([half + 12, half + 12, 34.0]) - glo) / vox).astype(int)
    origin = glo + 0.5 * vox
    state = np.full(shape, FREE, np.uint8)
    zc = origin[2] + np.arange(shape[2]) * vox
    state[:, :, zc <= 0.5 * vox] = OCCUPIED
    for (a, b) in boxes:
        ia = np.floor((np.array(a) - origin) / vox + 0.5).astype(int)
        ib = np.ceil((np.array(b) - origin) / vox - 0.5).astype(int) + 1
        state[ia[0]:ib[0], ia[1]:ib[1], max(ia[2], 0):ib[2]] = OCCUPIED
    state[[0, -1]] = UNKNOWN
    state[:, [0, -1]] = UNKNOWN
    state[:, :, [0, -1]] = UNKNOWN
    vm = VoxelMap(state, esdf_from_state(state, vox), origin, vox)
    return dense, nrm, vm, mesh, float(area)


def _commit() -> str:
    """The checked-out commit (with ``+`` when the tree has changes)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=ROOT).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, cwd=ROOT).stdout.strip()
    except OSError:
        return "unknown"
    return head + ("+" if dirty else "")


def _count_rays() -> dict:
    """Count the rays (and the process CPU seconds) of every first-hit cast of the plan from
    now on (``occlusion``: the observations' packed pair rays, where the code has them):
    the ray-casting share of the step."""
    from skyplan.geometry import visibility as vis

    tally = {"occlusion_rays": 0, "occlusion_cpu_s": 0.0, "first_hit_rays": 0,
             "first_hit_cpu_s": 0.0}

    def wrap(f, key):
        def g(scene, rays, *a, **k):
            c0 = time.process_time()
            out = f(scene, rays, *a, **k)
            tally[f"{key}_cpu_s"] += time.process_time() - c0
            tally[f"{key}_rays"] += len(rays)
            return out
        return g

    if hasattr(vis, "first_hit_rays"):           # the packed pair rays of observations
        vis.first_hit_rays = wrap(vis.first_hit_rays, "occlusion")
    vis.first_hit = wrap(vis.first_hit, "first_hit")
    return tally


def _rss_mb() -> float:
    """Current resident set of this process (MB)."""
    with open("/proc/self/status") as f:
        kb = next(int(ln.split()[1]) for ln in f if ln.startswith("VmRSS:"))
    return round(kb / 1024, 1)


def _nbytes(x) -> int:
    """Bytes held by the arrays of ``x`` (arrays, sparse matrices, tuples, observations)."""
    if x is None:
        return 0
    if isinstance(x, np.ndarray):
        return x.nbytes
    if hasattr(x, "indptr"):
        return x.data.nbytes + x.indices.nbytes + x.indptr.nbytes
    if isinstance(x, (tuple, list)):
        return sum(_nbytes(a) for a in x)
    if hasattr(x, "__dataclass_fields__"):
        return sum(_nbytes(getattr(x, k)) for k in x.__dataclass_fields__)
    return 0


def _track_memory() -> dict:
    """Per stage of the plan (the view graph's inputs and builder included): the resident
    set at its entry and exit, the peak so far at its exit, and the MB its main arrays hold
    (one entry per call)."""
    from skyplan.steps import viewpoints as vp

    mem: dict = {}

    def peak():
        return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)

    def wrap(name):
        f = getattr(vp, name)

        def g(*a, **k):
            r0 = _rss_mb()
            out = f(*a, **k)
            mem.setdefault(name, []).append({
                "rss_in_mb": r0, "rss_out_mb": _rss_mb(), "peak_out_mb": peak(),
                "out_mb": round(_nbytes(out) / 2**20, 1)})
            return out
        return g

    for name in ("observations", "graph_observations", "linkable_pool", "select_views",
                 "connect_views"):
        setattr(vp, name, wrap(name))
    base = vp.GraphBuilder

    class Builder(base):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            mem["graph_builder"] = {
                "incidence_mb": round((_nbytes(self.A) + _nbytes(self.AT)) / 2**20, 1),
                "graph_mb": round(_nbytes(self.graph) / 2**20, 1),
                "observations_in_mb": round(_nbytes(a[2:5]) / 2**20, 1),
                "links": int(len(self.graph.i)), "views": int(self.n_views),
                "rss_mb": _rss_mb(), "peak_mb": peak()}

    vp.GraphBuilder = Builder
    return mem


# named viewpoints overrides for part A (--variant) and part B (--variants)
VARIANTS = {
    "base": {},
    "cover2": {"cover_density": 2},       # the default before issue 17's session 8
    "far": {"pool_distance_factors": [0.7, 1.2]},
    "faronly": {"pool_distance_factors": [1.2]},
    "removal": {"removal_tolerance": 1.0},
    "removal3": {"removal_tolerance": 3.0},
    "faronly+removal": {"pool_distance_factors": [1.2], "removal_tolerance": 1.0},
    "faronly+removal3": {"pool_distance_factors": [1.2], "removal_tolerance": 3.0},
    "dense": {"cover_density": 4},
    "h5": {"h_target": 5.0},
    "dense+h5": {"cover_density": 4, "h_target": 5.0},
    "k+1": {"cover_margin_views": 1},
    "faronly+removal+k+1": {"pool_distance_factors": [1.2], "removal_tolerance": 1.0,
                            "cover_margin_views": 1},
    # the product option: the structure only, its ground told from the map (not the GT)
    "structure": {"targets": "structure"},
    "structure+h5": {"targets": "structure", "h_target": 5.0},
}


def one(n: int, method: str, variant: str = "base") -> dict:
    from skyplan.config import SkyplanConfig
    from skyplan.steps.viewpoints import plan

    # spacing 1 m: d = 5 m, overlaps 0.6/0.6 on the default camera -> footprint 5.1 x 3.4 m
    cfg = SkyplanConfig.model_validate({
        "planning": {"gsd_m": 0.000537, "overlap_front": 0.7, "overlap_side": 0.7,
                     "voxel_size_m": 0.2, "occupancy_voxel_m": 1.0, "method": method},
        "viewpoints": {"pool_cone_views": 2, **VARIANTS[variant]}})
    # compile the numba kernels first (cached on disk; a first run compiles them once)
    plan(*box_city(200, spacing=1.0)[:4], cfg)
    rays = _count_rays()
    mem = _track_memory()
    t0 = time.perf_counter()
    dense, nrm, vm, mesh, area = box_city(n, spacing=1.0)
    t_scene = time.perf_counter() - t0
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    load0 = round(os.getloadavg()[0], 2)
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
    res = plan(dense, nrm, vm, mesh, cfg)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    s = res.stats
    return {"target_samples": n, "method": method, "variant": variant,
            "samples": s["samples"],
            "dense_points": s["dense_points"], "mesh_area_m2": round(area, 1),
            "wall_s": round(wall, 3), "scene_build_s": round(t_scene, 2),
            "samples_per_s": round(s["samples"] / wall, 1), "cpu_s": round(cpu, 2),
            "samples_per_cpu_s": round(s["samples"] / max(cpu, 1e-9), 1),
            "load_avg_1min_before": load0,
            "load_avg_1min": round(os.getloadavg()[0], 2), "timings_s": s["timings_s"],
            "pool": s["pool"], "selected": s["selected"],
            "lower_bound_views_issue": s["lower_bound_views_issue"],
            "lower_bound_views_k_cover": s["lower_bound_views_k_cover"],
            "no_feasible_pose": s["no_feasible_pose"], "demand_met_frac": s["demand_met_frac"],
            "views_over_k_cover_bound": s.get("views_over_k_cover_bound"),
            "views_over_k_cover_bound_at_view_ranges":
                s.get("views_over_k_cover_bound_at_view_ranges"),
            "selected_range_median_m": s.get("selected_range_median_m"),
            "distance_m": s.get("distance_m"), "range_limit_m": s.get("range_limit_m"),
            "greedy_picks": s.get("greedy_picks"), "removed_views": s.get("removed_views"),
            "predicted_h_ge_3_frac": s.get("predicted_h_ge_3_frac"),
            "selection": s.get("selection"),
            "cover_points": s.get("cover_points"), "observation_pairs": s.get("observation_pairs"),
            "commit": _commit(), "rays": rays, "memory_by_stage": mem,
            "bridge_components_before": s.get("view_graph_components_before_bridging"),
            "bridge_views_added": s.get("bridge_views_added"),
            "rss_before_plan_mb": round(rss0, 1),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}


def scenes(names: list[str] | None = None, variants: list[str] | None = None) -> list[dict]:
    """Part B: the built-in scenes (``names``, default all) with the four method/selection
    pairs, or (``variants``) the tangent/reconstruct plan with each named override."""
    import open3d as o3d

    import tests.voxel_fixtures as vf
    from skyplan.formats.viewpoints import read_viewpoints
    from skyplan.formats.voxels import read_voxel_map
    from skyplan.geometry import coverage as cov
    from skyplan.geometry.sampling import even_subsample
    from skyplan.geometry.visibility import raycasting_scene
    from skyplan.scenes import get_scene
    from skyplan.steps import baseline
    from skyplan.steps import viewpoints as vp
    from skyplan.workspace import Workspace
    from tests.test_coverage import SCENES
    from tests.test_viewpoints import coarse_cfg

    out = []
    import tempfile

    for name, pl in SCENES.items():
        if names and name not in names:
            continue
        tmp = Path(tempfile.mkdtemp(prefix=f"vpbench-{name}-"))
        cfg = coarse_cfg(planning=pl)
        ws = Workspace(tmp)
        ws.save_config(cfg)
        mesh = vf.write_scene_voxels(ws, name, cfg)
        sc = get_scene(name)
        dense, dn = vp.read_surface(ws)
        gt = o3d.t.geometry.RaycastingScene()
        gt.add_triangles(o3d.core.Tensor(mesh[0].astype(np.float32)),
                         o3d.core.Tensor(mesh[1].astype(np.uint32)))
        idx = even_subsample(dense, vp.standoff(cfg)["spacing_m"], seed=0, normals=dn)
        cp = gt.compute_closest_points(o3d.core.Tensor(dense[idx].astype(np.float32)))
        n_true = cp["primitive_normals"].numpy()
        lab = sc.labels[cp["primitive_ids"].numpy()]
        vm = read_voxel_map(ws.occupancy)
        # the structure (every GT region but the ground) for the struct: variants
        cp_all = gt.compute_closest_points(o3d.core.Tensor(dense.astype(np.float32)))
        names_ = np.asarray(sc.label_names)[sc.labels[cp_all["primitive_ids"].numpy()]]
        structure = np.flatnonzero(names_ != "ground")
        runs = ([("tangent", "reconstruct", v) for v in variants] if variants else
                [("tangent", "reconstruct", "base"), ("tangent", "multicover", "base"),
                 ("tangent", "paper", "base"), ("normal", "reconstruct", "base")])
        for method, selection, variant in runs:
            struct = variant.startswith("struct:")
            key = variant.removeprefix("struct:")
            c = coarse_cfg(planning={**pl, "method": method},
                           viewpoints={"selection": selection, **VARIANTS.get(key, {})})
            u, dstats = vp.shooting_directions(dense, dn, idx, c,
                                               raycasting_scene(*vp.read_mesh(ws.voxel_mesh)),
                                               read_voxel_map(ws.occupancy))
            err = np.degrees(np.arccos(np.clip(-(u * n_true).sum(1), -1, 1)))
            load0 = round(os.getloadavg()[0], 2)
            t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
            if key == "orbit":                   # the orbit baseline, same settings
                baseline.run(ws, c, "orbit")
                vs_, st_ = read_viewpoints(ws.viewpoints), {}
            else:
                res = (vp.plan(dense, dn, vm, vp.read_mesh(ws.voxel_mesh), c, region=structure)
                       if struct else vp.run(ws, c, full=True))
                vs_, st_ = res.viewpoints, res.stats
            c1 = resource.getrusage(resource.RUSAGE_SELF)
            plan_cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
            plan_wall = time.perf_counter() - t0
            s = cov.coverage_on_mesh(mesh[0], mesh[1], sc.labels, sc.label_names,
                                     vs_, c, n_samples=20000, vm=vm)
            st_ = {"samples": len(idx), "selected": len(vs_.viewpoints),
                   "views_over_k_cover_bound": None, "pool": None, "no_feasible_pose": None,
                   "repaired": None, "timings_s": {}, **st_}
            regs = {k: v for k, v in s["per_region"].items() if k != "ground"}
            a_st = sum(v["area_m2"] for v in regs.values())
            struct_h3 = sum(v["area_m2"] * v["frac_h_ge3"] for v in regs.values()) / a_st
            struct_ge3 = sum(v["area_m2"] * v["frac_ge3"] for v in regs.values()) / a_st
            per_err = {ln: round(float(np.median(err[lab == i])), 2)
                       for i, ln in enumerate(sc.label_names) if (lab == i).any()}
            out.append({
                "scene": name, "method": method, "selection": selection, "variant": variant,
                "viewpoints_overrides": VARIANTS.get(key, {}),
                "plan_wall_s": round(plan_wall, 2), "plan_cpu_s": round(plan_cpu, 2),
                "planned": ("structure (GT)" if struct else "orbit" if key == "orbit" else
                            VARIANTS.get(key, {}).get("targets", "all")),
                "ground_points_from_map": st_.get("ground_points"),
                "structure_frac_ge3": round(struct_ge3, 4),
                "structure_frac_h_ge3": round(struct_h3, 4),
                "load_avg_1min_before": load0, "load_avg_1min": round(os.getloadavg()[0], 2),
                "samples": st_["samples"],
                "views_over_k_cover_bound": st_["views_over_k_cover_bound"],
                "views_over_k_cover_bound_at_view_ranges":
                    st_.get("views_over_k_cover_bound_at_view_ranges"),
                "selected_range_median_m": st_.get("selected_range_median_m"),
                "greedy_picks": st_.get("greedy_picks"),
                "removed_views": st_.get("removed_views"),
                "predicted_h_ge_3_frac": st_.get("predicted_h_ge_3_frac"),
                "per_region": {k: {q: (round(x, 3) if isinstance(x, float) else x)
                                   for q, x in v.items()} for k, v in s["per_region"].items()},
                "overlap": s.get("overlap"),
                "selected": st_["selected"], "pool": st_["pool"],
                "no_feasible_pose": st_["no_feasible_pose"],
                "repaired": st_["repaired"],
                "direction_err_deg_median": round(float(np.median(err)), 2),
                "direction_err_deg_p90": round(float(np.percentile(err, 90)), 2),
                "direction_wrong_side_frac": round(float((err > 90).mean()), 4),
                "direction_err_median_per_region": per_err,
                "side_flips": dstats.get("side_flips"),
                "gt_frac_ge1": round(s["frac_ge1"], 4), "gt_frac_ge3": round(s["frac_ge3"], 4),
                "gt_frac_h_ge3": round(s["frac_h_ge3"], 4), "gt_mean_h": round(s["mean_h"], 3),
                "per_region_frac_ge3": {k: round(v["frac_ge3"], 3)
                                        for k, v in s["per_region"].items()},
                "plan_s": st_["timings_s"]})
            reg = " ".join(f"{k} ≥3 {v['frac_ge3']:.3f} h≥3 {v['frac_h_ge3']:.3f}"
                           for k, v in s["per_region"].items() if k != "ground")
            print(f"{name:9s} {method:7s} {selection:11s} {variant:16s} "
                  f"views {out[-1]['selected']:5d}  structure ≥3 {struct_ge3:.3f} "
                  f"h≥3 {struct_h3:.3f}  {reg}  "
                  f"dir err med {out[-1]['direction_err_deg_median']:6.2f}° "
                  f"p90 {out[-1]['direction_err_deg_p90']:6.2f}°  "
                  f"GT ≥1 {s['frac_ge1']:.3f} ≥3 {s['frac_ge3']:.3f} h≥3 {s['frac_h_ge3']:.3f}",
                  flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-samples", type=int, default=1_000_000)
    ap.add_argument("--skip-scenes", action="store_true")
    ap.add_argument("--one", type=int, default=None)
    ap.add_argument("--method", default="tangent")
    ap.add_argument("--methods", default="tangent,normal")
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--min-samples", type=int, default=0)
    ap.add_argument("--out", default="viewpoints.json")
    ap.add_argument("--variant", default="base", choices=sorted(VARIANTS))
    ap.add_argument("--variants", default="", help="part B: comma-separated VARIANTS, "
                    "'struct:NAME' plans only the structure (not the ground), 'orbit' runs "
                    "the orbit baseline")
    ap.add_argument("--scenes", default="", help="part B: comma-separated scene names")
    ap.add_argument("--skip-sizes", action="store_true", help="part A not run")
    a = ap.parse_args()
    if a.one is not None:
        print(json.dumps(one(a.one, a.method, a.variant)))
        return
    rows = []
    for n in [10_000, 100_000, 1_000_000]:
        if n > a.max_samples or a.skip_sizes:
            break
        if n < a.min_samples:
            continue
        for method in a.methods.split(","):
            try:
                p = subprocess.run([sys.executable, __file__, "--one", str(n), "--method",
                                    method, "--variant", a.variant], capture_output=True,
                                   text=True, timeout=a.timeout,
                                   cwd=ROOT)
            except subprocess.TimeoutExpired:
                print(f"{n}: {method} timed out after {a.timeout} s", flush=True)
                rows.append({"target_samples": n, "method": method, "timeout_s": a.timeout})
                continue
            if p.returncode != 0:
                print(p.stderr[-2000:])
                rows.append({"target_samples": n, "method": method, "error": p.stderr[-300:]})
                continue
            r = json.loads(p.stdout.strip().splitlines()[-1])
            rows.append(r)
            print(f"{r['samples']:8d} samples {method:7s} {r['wall_s']:8.2f} s "
                  f"{r['samples_per_s']:9.0f}/s  cpu {r['cpu_s']:8.1f} s "
                  f"({r['samples_per_cpu_s']:.0f}/cpu-s, load {r['load_avg_1min']})  "
                  f"peak {r['peak_rss_mb']:7.0f} MB  "
                  f"stages {r['timings_s']}  views {r['selected']} "
                  f"(bounds {r['lower_bound_views_k_cover']:.0f} k-cover, "
                  f"{r['lower_bound_views_issue']:.0f} issue formula)", flush=True)
    quality = [] if a.skip_scenes else scenes(
        [x for x in a.scenes.split(",") if x], [x for x in a.variants.split(",") if x])
    res_dir = ROOT / "benchmarks" / "results"
    res_dir.mkdir(parents=True, exist_ok=True)
    # parts not run this time are kept from the previous results file
    old = {}
    if (res_dir / a.out).exists():
        old = json.loads((res_dir / a.out).read_text())
    out = {"machine": f"{platform.machine()} {os.cpu_count()} cores, "
                      "shared with other jobs while measured",
           "python": platform.python_version(),
           "throughput": sorted({(r["target_samples"], r["method"], r.get("variant", "base")): r
                                 for r in old.get("throughput", []) + rows}.values(),
                                key=lambda r: (r["target_samples"], r["method"],
                                               r.get("variant", "base"))),
           "scenes": quality or old.get("scenes", [])}
    (res_dir / a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {res_dir / a.out}")


if __name__ == "__main__":
    main()
