"""Calibration of the view-graph link rule against COLMAP's verified image pairs.

For a workspace that went through `reconstruct` (``WS/sfm/database.db``, ``WS/images/
poses.json``), every pair of planned photos is measured with the coverage step's visibility
rule on the fused mesh (20 000 area samples, full incidence limit): co-visible surface (m²),
overlap (share of the smaller view's samples), angle between the optical axes, baseline /
mean depth. Those stats are set beside the number of inlier matches COLMAP verified for the
pair, binned, and the components of the planned graph under a grid of rules are compared to
the components of the verified-pair graph at inlier thresholds (the incremental mapper
needs on the order of 100 inliers to chain images into one model).

    python benchmarks/viewgraph_calibration.py WS [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import sys
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAIR_ID = 2147483647  # COLMAP: pair_id = image_id1 * 2147483647 + image_id2


def verified_pairs(ws: Path, ids: np.ndarray) -> dict[tuple[int, int], int]:
    """(view index a < b) -> verified inliers, from COLMAP's database and poses.json."""
    poses = json.loads((ws / "images" / "poses.json").read_text())
    vid = {p["image"]: p["viewpoint_id"] for p in poses}
    index = {int(k): t for t, k in enumerate(ids)}
    db = sqlite3.connect(ws / "sfm" / "database.db")
    names = dict(db.execute("select image_id, name from images"))
    out = {}
    for pid, rows in db.execute("select pair_id, rows from two_view_geometries"):
        j = pid % PAIR_ID
        i = (pid - j) // PAIR_ID
        a, b = index[vid[names[i]]], index[vid[names[j]]]
        out[(min(a, b), max(a, b))] = int(rows)
    return out


def pair_stats(ws_root: Path):
    from skyplan.formats.meshes import read_mesh
    from skyplan.geometry.angles import direction_from_angles
    from skyplan.geometry.sampling import sample_mesh_area
    from skyplan.geometry.viewgraph import covisibility
    from skyplan.geometry.visibility import observations, raycasting_scene
    from skyplan.workspace import Workspace

    ws = Workspace(ws_root)
    cfg, vs = ws.load_config(), ws.load_viewpoints()
    v, t = read_mesh(ws.voxel_mesh, "mesh", "rerun fuse")
    pts, _, nrm, w = sample_mesh_area(v, t, 20000, seed=cfg.seed)
    cam, pl = vs.camera, cfg.planning
    r_gsd = pl.gsd_max_factor * pl.gsd_m * cam.focal_mm * 1e-3 / cam.pixel_pitch_m
    pos = vs.positions
    yaw = np.array([x.yaw_deg for x in vs.viewpoints])
    pitch = np.array([x.pitch_deg for x in vs.viewpoints])
    obs = observations(pos, yaw, pitch, cam, pts, nrm, r_gsd, pl.incidence_max_deg,
                       raycasting_scene(v, t), 0.01 + 1e-3 * r_gsd)
    i, j, sh, per = covisibility(obs.view, obs.sample, len(pos), len(pts))
    ax = direction_from_angles(yaw, pitch)
    ang = np.degrees(np.arccos(np.clip(np.einsum("nc,nc->n", ax[i], ax[j]), -1, 1)))
    cnt = np.bincount(obs.view, minlength=len(pos))
    dep = np.bincount(obs.view, weights=obs.range_m, minlength=len(pos)) / np.maximum(cnt, 1)
    base = np.linalg.norm(pos[i] - pos[j], axis=1) / (0.5 * (dep[i] + dep[j]))
    return (np.array(vs.ids), len(pos), i, j, sh * w, sh / np.minimum(per[i], per[j]), ang,
            base)


def components(n: int, i: np.ndarray, j: np.ndarray) -> list[int]:
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return sorted(np.bincount(connected_components(g, directed=False)[1]).tolist(),
                  reverse=True)[:8]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("ws", type=Path)
    ap.add_argument("--out", type=Path,
                    default=ROOT / "benchmarks" / "results" / "viewgraph_calibration.json")
    args = ap.parse_args()
    ids, n, i, j, sh, ov, ang, base = pair_stats(args.ws)
    inl = verified_pairs(args.ws, ids)
    inliers = np.array([inl.get((int(a), int(b)), -1) for a, b in zip(i, j, strict=True)])
    m = inliers >= 0
    out: dict = {"workspace": str(args.ws), "views": n, "covisible_pairs": int(len(i)),
                 "matched_pairs": int(m.sum()), "bins": {}, "rules": [], "verified": {}}

    def row(mask):
        x = inliers[mask & m]
        return {"pairs": int(len(x)), "median_inliers": float(np.median(x)) if len(x) else None,
                "frac_ge_100": round(float(np.mean(x >= 100)), 3) if len(x) else None}

    base_ok = (base >= 0.02) & (base <= 1.0)
    for name, val, edges, other in (
            ("shared_m2", sh, [2, 5, 10, 20, 1e9], (ang <= 45) & (ov >= 0.2)),
            ("overlap", ov, [0, 0.1, 0.2, 0.3, 0.5, 1.01], (ang <= 45) & (sh >= 2)),
            ("axis_deg", ang, [0, 15, 30, 45], (sh >= 2) & (ov >= 0.2))):
        out["bins"][name] = {f"{lo:g}-{hi:g}": row((val >= lo) & (val < hi) & other & base_ok)
                             for lo, hi in zip(edges[:-1], edges[1:], strict=True)}
    strong = inliers >= 100
    for msh in (2, 5, 8, 10, 15):
        for max_ax in (45, 35, 30):
            k = (sh >= msh) & (ov >= 0.2) & (ang <= max_ax) & base_ok
            out["rules"].append({
                "min_shared_m2": msh, "min_overlap": 0.2, "max_axis_deg": max_ax,
                "links": int(k.sum()),
                "precision_ge_100": round(float(np.mean(strong[k & m])), 3) if (k & m).any()
                else None,
                "recall_ge_100": round(float((k & strong).sum() / max(strong.sum(), 1)), 3),
                "components": components(n, i[k], j[k])})
    pa = np.array([a for a, _ in inl]), np.array([b for _, b in inl])
    pn = np.array(list(inl.values()))
    for thr in (15, 30, 100, 150):
        out["verified"][f"ge_{thr}"] = components(n, pa[0][pn >= thr], pa[1][pn >= thr])
    args.out.write_text(json.dumps(out, indent=1))
    for name, b in out["bins"].items():
        print(name, json.dumps(b))
    for r in out["rules"]:
        print(r)
    print("verified-pair graph components by inlier threshold:", out["verified"])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
