"""Why the planned view graph stays split: per component apart from the largest, where its
views are, what they see and how close the nearest link to another view comes to the rule.

Plans the workspace's viewpoints from its fused map (a full plan in memory; nothing in the
workspace is written) with the bridging stage recorded, then for each small component of
the final selection reports its size, centre, pitch range, the ground-truth regions its
views see (labels of the GT mesh nearest to the graph points they see) and, per view, the
best partner outside the component in the whole candidate pool: shared m², overlap, axis
angle, baseline/depth and which term of the link rule fails.

    python benchmarks/viewgraph_components.py WS [--set viewpoints.KEY=VALUE ...] [--out F]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _labels(ws, pts: np.ndarray) -> np.ndarray:
    """GT region label of the triangle nearest each point (-1 without a GT mesh)."""
    import open3d as o3d

    from skyplan.formats.meshes import read_mesh
    from skyplan.geometry.visibility import raycasting_scene

    if not ws.gt_mesh.exists() or not ws.gt_labels.exists():
        return np.full(len(pts), -1)
    v, t = read_mesh(ws.gt_mesh, "mesh", "")
    lab = np.load(ws.gt_labels)
    sc = raycasting_scene(v, t)
    q = sc.compute_closest_points(o3d.core.Tensor(pts.astype(np.float32)))
    return lab[q["primitive_ids"].numpy().astype(np.int64)]


def analyse(ws_root: Path, overrides: dict[str, float]) -> dict:
    from skyplan.geometry.viewgraph import GraphBuilder, LinkRule, _incidence, induced
    from skyplan.steps import viewpoints as vp
    from skyplan.workspace import Workspace

    ws = Workspace(ws_root)
    cfg = ws.load_config()
    if overrides:
        cfg = cfg.model_copy(update={"viewpoints": cfg.viewpoints.model_copy(
            update=overrides)})
    seen: dict = {}
    orig = vp.connect_views

    def spy(sel, pool_c, pool_d, cfg_, ctx, gobs=None):
        out = orig(sel, pool_c, pool_d, cfg_, ctx, gobs)
        seen.update(sel0=sel, pool_c=pool_c, pool_d=pool_d, ctx=ctx, gobs=gobs, out=out,
                    cfg=cfg_)
        return out

    vp.connect_views = spy
    t0 = time.perf_counter()
    try:
        dense, dense_n = vp.read_surface(ws)
        vm = ws.load_voxel_map()
        mesh = vp.read_mesh(ws.voxel_mesh)
        res = vp.plan(dense, dense_n, vm, mesh, cfg)
    finally:
        vp.connect_views = orig
    wall = time.perf_counter() - t0
    sel, br, gstats = seen["out"]
    ctx, cfg_ = seen["ctx"], seen["cfg"]
    rule = LinkRule.from_config(cfg_)
    cams = np.concatenate([seen["pool_c"], br.cams])
    axes = np.concatenate([seen["pool_d"], br.axes])
    gv, gs, gr = vp.graph_observations(cams, axes, ctx, cfg_)
    gb = GraphBuilder(cams, axes, gv, gs, gr, len(ctx.Q), rule, ctx.sample_area)
    chosen = np.zeros(len(cams), bool)
    chosen[sel] = True
    lab, sizes = induced(gb.graph, chosen).components()
    comp = np.full(len(cams), -1)
    comp[np.flatnonzero(chosen)] = lab
    # co-visible pairs (no rule) of the stranded views' rows only, to find each one's best
    # partner (the whole pool's pairs do not fit in memory on a city block)
    n = len(cams)
    A = _incidence(gv, gs, n, len(ctx.Q))
    per = np.asarray(A.sum(axis=1)).ravel().astype(np.int64)
    rows = np.flatnonzero(comp > 0)
    C = (A[rows] @ A.T).tocoo()
    i, j, sh = rows[C.row], C.col.astype(np.int64), np.rint(C.data).astype(np.int64)
    off = i != j
    i, j, sh = i[off], j[off], sh[off]
    mean_r = np.bincount(gv, weights=gr, minlength=n) / np.maximum(np.bincount(gv, minlength=n), 1)
    glab = _labels(ws, ctx.Q)
    names = (json.loads(ws.scene_info.read_text()).get("label_names", [])
             if ws.scene_info.exists() else [])
    n_pool0 = len(seen["pool_c"])
    comps = []
    for c in range(1, len(sizes)):
        members = np.flatnonzero(comp == c)
        vis = gs[np.isin(gv, members)]
        lv, lc = np.unique(glab[vis], return_counts=True)
        rows = []
        for v in members:
            m = ((i == v) | (j == v))
            other = np.where(i[m] == v, j[m], i[m])
            out = comp[other] != c
            other, s = other[out], sh[m][out]
            best = {}
            if len(other):
                k = int(np.argmax(s))
                o = int(other[k])
                ax = float(np.degrees(np.arccos(np.clip(axes[v] @ axes[o], -1, 1))))
                base = float(np.linalg.norm(cams[v] - cams[o]))
                dep = 0.5 * (mean_r[v] + mean_r[o])
                shared_m2 = float(s[k] * ctx.sample_area)
                ov = float(s[k] / max(1, min(per[v], per[o])))
                fails = [t for t, bad in (
                    ("shared", shared_m2 < rule.min_shared_m2),
                    ("overlap", ov < rule.min_overlap), ("axis", ax > rule.max_axis_deg),
                    ("baseline_max", base > rule.max_baseline_ratio * dep),
                    ("baseline_min", base < rule.min_baseline_ratio * dep)) if bad]
                best = {"partner": o, "partner_selected": bool(chosen[o]),
                        "partner_component": int(comp[o]), "shared_m2": round(shared_m2, 2),
                        "overlap": round(ov, 3), "axis_deg": round(ax, 1),
                        "baseline_over_depth": round(base / max(dep, 1e-9), 3),
                        "fails": fails}
            h, p = vp.angles_from_direction(axes[v:v + 1])
            rows.append({"view": int(v), "generated": bool(v >= n_pool0),
                         "pos": np.round(cams[v], 2).tolist(), "pitch_deg": round(float(p[0]), 1),
                         "sees_m2": round(float(per[v] * ctx.sample_area), 2),
                         "depth_m": round(float(mean_r[v]), 2), "best_link_outside": best})
        comps.append({"component": c, "size": int(len(members)),
                      "centre": np.round(cams[members].mean(0), 2).tolist(),
                      "sees": {(names[int(a)] if 0 <= int(a) < len(names) else str(int(a))):
                               int(b) for a, b in zip(lv, lc, strict=True)},
                      "views": rows[:12]})
    st = res.stats
    return {"workspace": str(ws_root), "overrides": overrides, "wall_s": round(wall, 1),
            "views": int(chosen.sum()), "pool": int(n_pool0),
            "unlinkable_candidates": st.get("unlinkable_candidates"),
            "probe_candidates": st.get("probe_candidates"),
            "before_bridging": gstats.get("view_graph_sizes_before_bridging"),
            "after": sizes.tolist()[:30], "components": int(len(sizes)),
            "bridge_views_added": gstats.get("bridge_views_added"),
            "bridge_views_generated": gstats.get("bridge_views_generated"),
            "bridge_candidates_generated": gstats.get("bridge_candidates_generated"),
            "points_ge_k_frac_of_coverable": st.get("points_ge_k_frac_of_coverable"),
            "small_components": comps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ws", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="viewpoints.KEY=VALUE")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    ov = {}
    for s in a.set:
        k, v = s.split("=", 1)
        ov[k.removeprefix("viewpoints.")] = json.loads(v)
    load0 = open("/proc/loadavg").read().split()[0]
    r = analyse(a.ws, ov)
    r["load_before_after"] = [float(load0), float(open("/proc/loadavg").read().split()[0])]
    txt = json.dumps(r, indent=1)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(txt + "\n")
    print(txt)


if __name__ == "__main__":
    main()
