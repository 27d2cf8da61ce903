"""Where the eave undersides are lost, stage by stage (issue 17).

Plans a workspace's fused map again (read-only: nothing is written to the workspace) with the
planner's stages wrapped, and counts for one region (default the pavilion's
``eave_underside``) what each stage keeps:

- fused (dense) points and cover points there (nearest ground-truth triangle's label, within
  0.3 m, facing the region's side: for an underside, fused normal z < -0.5);
- their capacity (pool views that see them at the planner's incidence) before the probe,
  after it and after the unlinkable candidates are dropped; valid probe poses per point;
- the probe candidates generated, kept by ``linkable_pool``, selected;
- on the ground truth (views counted as ``skyplan coverage`` counts them, at
  ``planning.incidence_max_deg``): the region's area with >= k valid views for the
  selection, the whole pool before / after the link filter and the probe candidates alone,
  and the geometric ceiling (>= k valid probe poses on the GT samples).

    python benchmarks/eave_stages.py [WS] [--region eave_underside] [--set viewpoints.k=v ...]

Prints one JSON object and writes it to benchmarks/results/eave_stages.json (``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "2")

import numpy as np  # noqa: E402

from skyplan.config import SkyplanConfig  # noqa: E402
from skyplan.geometry.sampling import sample_mesh_area  # noqa: E402
from skyplan.geometry.visibility import observations, probe_poses, raycasting_scene  # noqa: E402
from skyplan.scenes import HIDDEN_LABELS, read_gt_labels  # noqa: E402
from skyplan.steps import viewpoints as vp  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def load() -> float:
    return round(os.getloadavg()[0], 2)


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def with_settings(cfg: SkyplanConfig, sets: list[str]) -> SkyplanConfig:
    """``cfg`` with dotted ``section.key=value`` overrides (values parsed as JSON or text)."""
    data = cfg.model_dump(mode="json")
    for s in sets:
        key, _, val = s.partition("=")
        sec, name = key.split(".", 1)
        try:
            data[sec][name] = json.loads(val)
        except json.JSONDecodeError:
            data[sec][name] = val
    return SkyplanConfig.model_validate(data)


def region_of(points: np.ndarray, normals: np.ndarray, gscene, labels: np.ndarray,
              li: int, down: bool) -> np.ndarray:
    """Points whose nearest GT triangle (within 0.3 m) has label ``li`` (and, for an
    underside, whose normal faces down)."""
    import open3d as o3d

    if not len(points):
        return np.zeros(0, bool)
    ans = gscene.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
    prim = ans["primitive_ids"].numpy().astype(np.int64)
    near = np.linalg.norm(ans["points"].numpy() - points, axis=1) <= 0.3
    m = near & (labels[prim] == li)
    return m & (normals[:, 2] < -0.5) if down else m


def gt_valid(pos, head, pitch, cam, pts, nrm, cfg, gscene, r_gsd):
    """(view, sample) of the valid observations of GT samples, as `skyplan coverage` counts
    them (in frame, unoccluded on the GT mesh, incidence and GSD limits)."""
    if not len(pos):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    o = observations(pos, head, pitch, cam, pts, nrm, r_gsd, 85.0 - 1e-9, gscene,
                     occlusion_tol=0.01 + 1e-3 * r_gsd)
    gsd = o.range_m * cam.pixel_pitch_m / (cam.focal_mm * 1e-3)
    ok = ((o.cos_inc >= math.cos(math.radians(cfg.planning.incidence_max_deg)) - 1e-9)
          & (gsd <= cfg.planning.gsd_max_factor * cfg.planning.gsd_m * (1 + 1e-9)))
    return o.view[ok].astype(np.int64), o.sample[ok].astype(np.int64)


def gt_count(pos, head, pitch, cam, pts, nrm, cfg, gscene, r_gsd) -> np.ndarray:
    """Valid views per GT sample."""
    return np.bincount(gt_valid(pos, head, pitch, cam, pts, nrm, cfg, gscene, r_gsd)[1],
                       minlength=len(pts))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("workspace", nargs="?", default="/tmp/s17demo")
    ap.add_argument("--region", default="eave_underside")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results"
                    / "eave_stages.json")
    args = ap.parse_args()
    out: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores",
                 "workspace": args.workspace, "region": args.region, "settings": args.sets,
                 "load_before": load()}
    ws = Workspace(Path(args.workspace))
    cfg = with_settings(ws.load_config(), args.sets)
    dense, dense_n = vp.read_surface(ws)
    vm = ws.load_voxel_map()
    mesh = vp.read_mesh(ws.voxel_mesh)
    gv, gt = vp.read_mesh(ws.gt_mesh)
    labels = read_gt_labels(ws, len(gt))
    names = json.loads(ws.scene_info.read_text())["label_names"]
    li = names.index(args.region)
    down = "underside" in args.region
    gscene = raycasting_scene(gv, gt)
    k = cfg.planning.min_views
    rec: dict = {}

    orig_probe, orig_link, orig_sel = vp.probe_candidates, vp.linkable_pool, vp.select_views

    def probe_wrap(Q, Qn, cap, obs, pool_c, *a, **kw):
        rec["Q"], rec["Qn"], rec["cap0"], rec["n_before_probe"] = Q, Qn, cap.copy(), len(pool_c)
        r = orig_probe(Q, Qn, cap, obs, pool_c, *a, **kw)
        rec["cap1"], rec["n_after_probe"] = r[7].copy(), len(r[0])
        return r

    def link_wrap(pool, obs, cap, ctx, cfg_, n_fixed, fstats):
        rec["pool_before"] = tuple(np.array(x) for x in pool)
        gvw, _, _ = vp.graph_observations(pool[0], pool[1], ctx, cfg_)
        seen = np.bincount(gvw, minlength=len(pool[0])) * ctx.sample_area
        vc = cfg_.viewpoints
        rec["link_keep"] = seen >= max(vc.graph_min_view_m2, vc.graph_min_shared_m2) - 1e-12
        rec["link_seen_m2"] = seen
        r = orig_link(pool, obs, cap, ctx, cfg_, n_fixed, fstats)
        rec["cap2"] = r[2].copy()
        rec["obs"] = r[1]
        return r

    def sel_wrap(obs, pool_c, Q, Qn, cap, cfg_, geo, *a):
        r = orig_sel(obs, pool_c, Q, Qn, cap, cfg_, geo, *a)
        rec["sel"], rec["h_pred"] = r[0], r[2]
        return r

    vp.probe_candidates, vp.linkable_pool, vp.select_views = probe_wrap, link_wrap, sel_wrap
    t0, c0 = time.perf_counter(), cpu_s()
    try:
        res = vp.plan(dense, dense_n, vm, mesh, cfg, space=vp.airport_space(vm, cfg))
    finally:
        vp.probe_candidates, vp.linkable_pool, vp.select_views = orig_probe, orig_link, orig_sel
    out["plan_wall_s"], out["plan_cpu_s"] = round(time.perf_counter() - t0, 1), round(
        cpu_s() - c0, 1)
    st = res.stats
    out["views"] = len(res.viewpoints.viewpoints)
    out["plan_stats"] = {x: st.get(x) for x in (
        "samples", "pool", "probe_candidates", "unlinkable_candidates", "cover_points",
        "densified_targets", "densified_feasible", "no_feasible_pose")}
    out["view_graph_components"] = st.get("view_graph", {}).get("components")

    # --- the planner's side: fused points, cover points, capacity, probes
    pcfg = vp.planning_config(cfg)
    dm = region_of(dense, dense_n, gscene, labels, li, down)
    Q, Qn = rec["Q"], rec["Qn"]
    qm = region_of(Q, Qn, gscene, labels, li, down)
    qi = np.flatnonzero(qm)
    pi, _, _ = probe_poses(Q[qi], Qn[qi], vm, vp.raycasting_scene(*mesh), pcfg)
    npr = np.bincount(pi, minlength=len(qi))
    obs = rec["obs"]
    chosen = np.zeros(len(rec["pool_before"][0]) - int((~rec["link_keep"]).sum()), bool)
    chosen[rec["sel"]] = True
    c_sel = np.bincount(obs.sample[chosen[obs.view]], minlength=len(Q))
    nb, na = rec["n_before_probe"], rec["n_after_probe"]
    keep = rec["link_keep"]
    is_probe = np.zeros(len(keep), bool)
    is_probe[nb:na] = True
    kept_idx = np.flatnonzero(keep)           # pool index after the link filter -> before
    sel_before = kept_idx[rec["sel"][rec["sel"] < len(kept_idx)]]
    out["planner"] = {
        "planning_incidence_deg": pcfg.planning.incidence_max_deg,
        "dense_points_in_region": int(dm.sum()),
        "cover_points_in_region": int(qm.sum()),
        "cover_points_total": int(len(Q)),
        "region_points_cap0_ge_k": int((rec["cap0"][qi] >= k).sum()),
        "region_points_cap0_zero": int((rec["cap0"][qi] == 0).sum()),
        "region_points_probed (cap0 < k)": int((rec["cap0"][qi] < k).sum()),
        "region_points_valid_probes_ge_k": int((npr >= k).sum()),
        "region_points_valid_probes_ge_1": int((npr >= 1).sum()),
        "region_points_cap1_ge_k": int((rec["cap1"][qi] >= k).sum()),
        "region_points_cap2_ge_k": int((rec["cap2"][qi] >= k).sum()),
        "region_points_selected_ge_k": int((c_sel[qi] >= k).sum()),
        "region_points_h_pred_ge_3": (None if rec["h_pred"] is None else
                                      int((rec["h_pred"][qi] >= 3).sum())),
        "probe_candidates": int(na - nb),
        "probe_candidates_linkable": int(keep[nb:na].sum()),
        "probe_candidates_selected": int(is_probe[sel_before].sum()),
        "probe_seen_m2_median": (float(np.median(rec["link_seen_m2"][nb:na]))
                                 if na > nb else None),
        "unlinkable_total": int((~keep).sum()),
        "unlinkable_probe": int((~keep[nb:na]).sum()),
    }

    # --- the ground truth: the region's area with >= k valid views per view set
    tri_idx = np.arange(len(gt))
    hidden = [names.index(h) for h in HIDDEN_LABELS if h in names]
    tri_idx = tri_idx[~np.isin(labels, hidden)]
    pts, tri, nrm, _ = sample_mesh_area(gv, gt[tri_idx], cfg.viewpoints.coverage_samples,
                                        seed=cfg.seed)
    m = labels[tri_idx[tri]] == li
    pts, nrm = pts[m], nrm[m]
    cam = res.viewpoints.camera
    r_gsd = cfg.planning.gsd_max_factor * cam.distance_for_gsd(cfg.planning.gsd_m)
    pb = rec["pool_before"]                    # cams, axes, targets, normals, heading, pitch

    def frac(idx: np.ndarray) -> float:
        c = gt_count(pb[0][idx], pb[4][idx], pb[5][idx], cam, pts, nrm, cfg, gscene, r_gsd)
        return round(float((c >= k).mean()), 4)

    vs = res.viewpoints
    yaw = np.array([v.yaw_deg for v in vs.viewpoints])
    pit = np.array([v.pitch_deg for v in vs.viewpoints])
    pv, ps = gt_valid(vs.positions, yaw, pit, cam, pts, nrm, cfg, gscene, r_gsd)
    c_plan = np.bincount(ps, minlength=len(pts))
    pi2, _, _ = probe_poses(pts, nrm, vm, gscene, cfg)
    ceil = np.bincount(pi2, minlength=len(pts)) >= k
    out["gt"] = {
        "samples": int(len(pts)),
        "ceiling_ge_k": round(float(ceil.mean()), 4),
        "plan_ge_k": round(float((c_plan >= k).mean()), 4),
        "plan_ge_k_of_ceiling": round(float(((c_plan >= k) & ceil).mean()
                                            / max(ceil.mean(), 1e-12)), 4),
        "plan_ge_1": round(float((c_plan >= 1).mean()), 4),
        "pool_before_link_ge_k": frac(np.arange(len(keep))),
        "pool_after_link_ge_k": frac(kept_idx),
        "probes_before_link_ge_k": frac(np.arange(nb, na)),
        "probes_after_link_ge_k": frac(np.arange(nb, na)[keep[nb:na]]),
        "pool_without_probes_ge_k": frac(np.arange(nb)),
        "selected_views_seeing_region (>= 1 valid)": int(len(np.unique(pv))),
    }
    out["load_after"] = load()
    print(json.dumps(out, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
