"""`skyplan evaluate`: the reconstructed model against the ground truth (paper §5.2 protocol).

1. Monte Carlo sampling of the GT mesh (area-weighted triangles, uniform barycentric points;
   each sample keeps its triangle id, so region labels and normals carry over).
2. Voxel filter of both clouds (``evaluate.voxel_m``), one point kept per voxel.
3. Coarse registration by FPFH features + RANSAC, only when the model is not geo-registered
   (after a scale normalisation: an unregistered SfM model has no metric scale).
4. ICP refinement (point-to-plane on the GT normals; with scale when not geo-registered).
5. Nearest-neighbour distances reconstructed -> GT (accuracy side) and GT -> reconstructed
   (completeness side): mean / median / percentiles, histogram (Fig. 10b), accuracy,
   completeness and F-score at tau (Tanks and Temples), per region; coloured error cloud
   (Fig. 9c). Also the exact point-to-mesh distances, the SfM figures from
   ``sfm/report.json`` and the predicted coverage from ``coverage/report.json``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.meshes import read_mesh, read_points
from skyplan.scenes import read_gt_labels
from skyplan.workspace import Workspace, atomic_dir, read_json, write_json

SECTIONS = ("evaluate", "seed")


@dataclass
class EvalResult:
    report: dict[str, Any] = field(default_factory=dict)


# --- protocol pieces (pure functions, reused by tests and compare) ---------------------------
def sample_mesh(vertices: np.ndarray, triangles: np.ndarray, n: int,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-weighted Monte Carlo samples of a mesh -> (points (n,3), triangle ids (n,))."""
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if area.sum() <= 0:
        raise InputError("ground-truth mesh has zero area", None, "reinstall the scene")
    tri = rng.choice(len(t), size=int(n), p=area / area.sum())
    r1 = np.sqrt(rng.random(int(n)))
    r2 = rng.random(int(n))
    pts = ((1 - r1)[:, None] * a[tri] + (r1 * (1 - r2))[:, None] * b[tri]
           + (r1 * r2)[:, None] * c[tri])
    return pts, tri


def triangle_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def voxel_filter(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices keeping one point (the first) per voxel of size ``voxel``."""
    keys = np.floor(np.asarray(points) / voxel).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    return np.sort(idx)


def _pcd(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    p = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))
    if normals is not None:
        p.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=float))
    return p


def _robust_extent(p: np.ndarray) -> float:
    """Rotation-invariant size: RMS distance to the centroid of the nearest 95 % of points."""
    r = np.linalg.norm(p - np.median(p, axis=0), axis=1)
    r = np.sort(r)[: max(1, int(0.95 * len(r)))]
    return float(np.sqrt((r**2).mean()))


def _salient(pc: o3d.geometry.PointCloud, radius: float) -> np.ndarray:
    """Indices of non-planar points (edges, corners): surface variation above 0.04, else the
    most curved 10 %."""
    pc.estimate_covariances(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    ev = np.linalg.eigvalsh(np.asarray(pc.covariances))
    var = ev[:, 0] / np.maximum(ev.sum(axis=1), 1e-12)
    idx = np.flatnonzero(var > 0.04)
    if len(idx) < 100:
        idx = np.argsort(var)[-max(100, len(var) // 10):]
    return np.sort(idx)


def similarity_icp(src: np.ndarray, tgt: np.ndarray, tgt_normals: np.ndarray, T: np.ndarray,
                   max_dist: float, iterations: int) -> np.ndarray:
    """Point-to-plane ICP for a similarity (scale, rotation, translation), Gauss-Newton on
    the linearised residual n . ((1+ds) p + w x p + dt - q); returns the refined 4x4."""
    tree = cKDTree(tgt)
    T = np.asarray(T, dtype=float).copy()
    for _ in range(iterations):
        p = src @ T[:3, :3].T + T[:3, 3]
        d, j = tree.query(p, distance_upper_bound=max_dist, workers=2)
        ok = np.isfinite(d)
        if ok.sum() < 10:
            break
        p, q, n = p[ok], tgt[j[ok]], tgt_normals[j[ok]]
        c = p.mean(axis=0)  # linearise about the centroid: better conditioned scale
        pc = p - c
        A = np.column_stack([np.einsum("ij,ij->i", n, pc), np.cross(pc, n), n])
        b = np.einsum("ij,ij->i", n, q - p)
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        ds, w, dt = x[0], x[1:4], x[4:7]
        th = np.linalg.norm(w)
        R = np.eye(3) if th < 1e-12 else o3d.geometry.get_rotation_matrix_from_axis_angle(w)
        step = np.eye(4)
        step[:3, :3] = (1.0 + ds) * R
        step[:3, 3] = c + dt - step[:3, :3] @ c
        T = step @ T
        if abs(ds) < 1e-7 and th < 1e-7 and np.linalg.norm(dt) < 1e-7:
            break
    return T


def register(recon: np.ndarray, gt: np.ndarray, gt_normals: np.ndarray, georegistered: bool,
             cfg: SkyplanConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """4x4 similarity taking reconstructed points into the GT frame, with a report."""
    ev = cfg.evaluate
    voxel = ev.voxel_m
    o3d.utility.random.seed(int(cfg.seed))
    T = np.eye(4)
    info: dict[str, Any] = {"coarse": "none (model geo-registered)" if georegistered else ""}
    tgt = _pcd(gt, gt_normals)
    icp_dist = ev.icp_max_distance_m or 3.0 * voxel
    if georegistered:
        overlap = o3d.pipelines.registration.evaluate_registration(
            _pcd(recon), tgt, icp_dist, np.eye(4)).fitness
        if overlap < 0.2:  # said geo-registered, but it is not in the GT frame: register
            georegistered = False
            info["geo_overlap_fitness"] = float(overlap)
    if not georegistered:
        s = _robust_extent(gt) / max(_robust_extent(recon), 1e-12)
        c_r, c_g = np.median(recon, axis=0), np.median(gt, axis=0)
        T0 = np.eye(4)
        T0[:3, :3] *= s
        T0[:3, 3] = c_g - s * c_r
        src = _pcd(recon)
        src.transform(T0)
        rad = ev.fpfh_radius_voxels * voxel
        reg = o3d.pipelines.registration
        src.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        feats = []
        for pc in (src, tgt):
            f = reg.compute_fpfh_feature(
                pc, o3d.geometry.KDTreeSearchParamHybrid(radius=rad, max_nn=100))
            idx = _salient(pc, 2.0 * voxel)  # planes (ground!) match anywhere: leave them out
            sub = pc.select_by_index(idx)
            fs = reg.Feature()
            fs.data = np.asarray(f.data)[:, idx]
            feats.append((sub, fs))
        dist = 1.5 * voxel
        res = reg.registration_ransac_based_on_feature_matching(
            feats[0][0], feats[1][0], feats[0][1], feats[1][1], False, dist,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
             reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(ev.ransac_iterations, 0.9999))
        T = res.transformation @ T0
        info.update(coarse="FPFH + RANSAC (after scale normalisation)"
                    + (" — the geo-registered model did not overlap the GT" if
                       "geo_overlap_fitness" in info else ""),
                    coarse_fitness=float(res.fitness), initial_scale=float(s))
    reg = o3d.pipelines.registration
    src = _pcd(recon)
    crit = reg.ICPConvergenceCriteria(max_iteration=ev.icp_max_iterations)
    if georegistered:
        res = reg.registration_icp(src, tgt, icp_dist, T,
                                   reg.TransformationEstimationPointToPlane(), crit)
    else:  # a scale is still free: point-to-point with scaling, then point-to-plane Sim3
        res = reg.registration_icp(src, tgt, icp_dist, T,
                                   reg.TransformationEstimationPointToPoint(True), crit)
        T_sim = similarity_icp(recon, gt, gt_normals, np.asarray(res.transformation),
                               icp_dist, ev.icp_max_iterations)
        res = reg.evaluate_registration(src, tgt, icp_dist, T_sim)
        res.transformation = T_sim
    T = np.asarray(res.transformation)
    info.update(icp=("point-to-plane" if georegistered else
                     "point-to-point with scale, then point-to-plane similarity"),
                icp_max_distance_m=float(icp_dist), icp_fitness=float(res.fitness),
                icp_inlier_rmse_m=float(res.inlier_rmse),
                transform=[[round(float(x), 9) for x in row] for row in T],
                scale=float(np.cbrt(np.linalg.det(T[:3, :3]))))
    return T, info


def distance_stats(d: np.ndarray) -> dict[str, float]:
    if d.size == 0:
        return {"mean_m": float("nan")}
    q = np.percentile(d, [25, 50, 75, 90, 95, 99])
    return {"mean_m": float(d.mean()), "median_m": float(q[1]), "p25_m": float(q[0]),
            "p75_m": float(q[2]), "p90_m": float(q[3]), "p95_m": float(q[4]),
            "p99_m": float(q[5]), "max_m": float(d.max()), "rms_m": float(np.sqrt((d**2).mean()))}


def fscore(acc: float, comp: float) -> float:
    return 0.0 if acc + comp <= 0 else 2 * acc * comp / (acc + comp)


# --- the step ----------------------------------------------------------------------------------
def _finite(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def run(ws: Workspace, cfg: SkyplanConfig) -> EvalResult:
    """Score the dense (``WS/sfm/dense.ply``) or sparse (``points.ply``) model against
    ``WS/scene/gt_mesh.ply`` into ``WS/eval/``."""
    started = time.time()
    ev = cfg.evaluate
    if not ws.gt_mesh.exists():
        raise InputError("no ground truth to evaluate against", str(ws.gt_mesh),
                         "evaluate needs a synthetic scene (skyplan init --scene NAME)")
    model_path, model_kind = scored_model(ws, ev.model)
    V, F = read_mesh(ws.gt_mesh, "ground-truth mesh", "reinstall the scene")
    labels, names = None, []
    if ws.gt_labels.exists():
        labels = read_gt_labels(ws, len(F))
        info = read_json(ws.scene_info, "scene info") if ws.scene_info.exists() else {}
        names = list(info.get("label_names", []))
    rec_pcd = read_points(model_path, f"reconstructed {model_kind} point cloud",
                          "rerun `skyplan reconstruct`")
    recon_raw = np.asarray(rec_pcd.points)
    if len(recon_raw) < 10:
        raise InputError(f"only {len(recon_raw)} reconstructed points", str(model_path),
                         "rerun `skyplan reconstruct` with more images")
    sfm = read_json(ws.sfm_report, "SfM report") if ws.sfm_report.exists() else {}
    geo = bool(sfm.get("georegistered", False))

    excluded = [nm for nm in ev.exclude_regions if nm in names]
    if labels is not None and excluded:
        keep_tri = ~np.isin(labels, [names.index(nm) for nm in excluded])
        if not keep_tri.any():
            raise InputError("every ground-truth triangle is in an excluded region",
                             "evaluate.exclude_regions", "exclude fewer regions")
        F, labels = F[keep_tri], labels[keep_tri]
    rng = np.random.default_rng(int(cfg.seed))
    area = float(0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                                      axis=1).sum())
    n_samples = int(min(ev.max_gt_samples, max(1000, area / ev.voxel_m**2
                                               * ev.gt_samples_per_voxel)))
    gt_all, tri_all = sample_mesh(V, F, n_samples, rng)
    keep = voxel_filter(gt_all, ev.voxel_m)
    gt, tri = gt_all[keep], tri_all[keep]
    gt_n = triangle_normals(V, F)[tri]
    recon = recon_raw[voxel_filter(recon_raw, ev.voxel_m)]

    T, reg_info = register(recon, gt, gt_n, geo, cfg)
    recon_t = recon @ T[:3, :3].T + T[:3, 3]

    tau = ev.threshold_m
    tree_gt = cKDTree(gt)
    d_acc, nn = tree_gt.query(recon_t, workers=2)
    d_comp, _ = cKDTree(recon_t).query(gt, workers=2)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)),
                        o3d.core.Tensor(F.astype(np.uint32)))
    d_mesh = scene.compute_distance(o3d.core.Tensor(recon_t.astype(np.float32))).numpy()
    acc = float((d_acc <= tau).mean())
    comp = float((d_comp <= tau).mean())
    st = distance_stats(d_acc)

    per_region: dict[str, Any] = {}
    coverage = read_json(ws.coverage_dir / "report.json", "coverage report") \
        if (ws.coverage_dir / "report.json").exists() else None
    cov_gt = (coverage or {}).get("surfaces", {}).get("gt") if coverage else None
    if labels is not None:
        lab_gt = labels[tri]
        lab_rec = lab_gt[nn]
        for k in np.unique(labels):
            name = names[k] if 0 <= k < len(names) else str(int(k))
            g = lab_gt == k
            r = lab_rec == k
            if not g.any():
                continue
            entry = {"gt_points": int(g.sum()), "recon_points": int(r.sum()),
                     "completeness": float((d_comp[g] <= tau).mean()),
                     "accuracy": float((d_acc[r] <= tau).mean()) if r.any() else None,
                     "error_median_m": float(np.median(d_acc[r])) if r.any() else None,
                     "error_mean_m": float(d_acc[r].mean()) if r.any() else None}
            entry["fscore"] = fscore(entry["accuracy"] or 0.0, entry["completeness"])
            pr = (cov_gt or {}).get("per_region", {}).get(name)
            if pr:
                entry["predicted_frac_ge1"] = pr.get("frac_ge1")
                entry["predicted_frac_ge3"] = pr.get("frac_ge3")
            per_region[name] = entry

    hmax = ev.histogram_max_m or 5.0 * tau
    edges = np.linspace(0.0, hmax, ev.histogram_bins + 1)
    counts, _ = np.histogram(np.clip(d_acc, 0, hmax * (1 - 1e-9)), bins=edges)
    counts_c, _ = np.histogram(np.clip(d_comp, 0, hmax * (1 - 1e-9)), bins=edges)

    report: dict[str, Any] = {
        "protocol": "paper §5.2: Monte Carlo GT sampling, voxel filter, "
                    + ("ICP" if geo else "FPFH+RANSAC then ICP") + ", nearest-neighbour distances",
        "tau_m": tau, "voxel_m": ev.voxel_m,
        "error_mean_m": st["mean_m"], "error_median_m": st["median_m"],
        "error_p90_m": st["p90_m"], "error": st,
        "accuracy": acc, "completeness": comp, "fscore": fscore(acc, comp),
        "completeness_error": distance_stats(d_comp),
        "point_to_mesh": {**distance_stats(d_mesh),
                          "accuracy": float((d_mesh <= tau).mean())},
        "registered_images": sfm.get("registered_images"),
        "captured_images": sfm.get("captured_images"),
        "mean_reprojection_error_px": sfm.get("mean_reprojection_error_px"),
        "model": model_kind, "model_ply": model_path.name,
        "dense": sfm.get("dense"), "georegistered": geo,
        "points": {"recon_raw": int(len(recon_raw)), "recon_voxel": int(len(recon)),
                   "gt_samples": int(n_samples), "gt_voxel": int(len(gt))},
        "gt_area_m2": area, "excluded_regions": excluded,
        "registration": reg_info,
        "per_region": per_region,
        "histogram": {"bin_edges_m": [float(x) for x in edges], "counts": counts.tolist(),
                      "completeness_counts": counts_c.tolist(),
                      "last_bin_includes_larger": True},
        "predicted_coverage": None if cov_gt is None else {
            k: cov_gt.get(k) for k in ("frac_ge1", "frac_ge3", "frac_h_ge3")},
    }
    with atomic_dir(ws.eval_dir) as tmp:
        write_json(tmp / ws.eval_report.name, _finite(report))
        _histogram_png(tmp / ws.eval_histogram.name, d_acc, d_comp, edges, tau)
        _error_cloud(tmp / ws.eval_error_cloud.name, recon_t, d_acc, hmax)
        _error_cloud_png(tmp / ws.eval_error_png.name, recon_t, d_acc, hmax,
                         f"{model_kind} model: distance to GT (paper Fig. 9c)")
    ws.write_manifest("evaluate", cfg, SECTIONS,
                      [ws.gt_mesh, ws.gt_labels, model_path, ws.sfm_report,
                       ws.coverage_dir / "report.json"],
                      [ws.eval_report, ws.eval_histogram, ws.eval_error_cloud,
                       ws.eval_error_png], started)
    return EvalResult(report=report)


def scored_model(ws: Workspace, which: str) -> tuple[Path, str]:
    """The point cloud ``evaluate.model`` asks for -> (path, "dense" | "sparse")."""
    if which in ("auto", "dense") and ws.sfm_dense.exists():
        return ws.sfm_dense, "dense"
    if which == "dense":
        raise InputError("no dense model", str(ws.sfm_dense),
                         "run `skyplan reconstruct` with reconstruct.dense: auto, or set "
                         "evaluate.model: sparse")
    if not ws.sfm_points.exists():
        raise InputError("no reconstructed points", str(ws.sfm_points),
                         "run `skyplan reconstruct` first")
    return ws.sfm_points, "sparse"


def _error_cloud_png(path: Path, points: np.ndarray, d: np.ndarray, dmax: float,
                     title: str) -> None:
    """The error cloud from above, the south and the west, coloured like the PLY."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 5), dpi=90)
    panels = [(0, 1, 2, 1, "from above (x, y)"), (0, 2, 1, -1, "from the south (x, z)"),
              (1, 2, 0, 1, "from the west (y, z)")]
    sc = None
    for ax, (i, j, depth, sgn, name) in zip(axes, panels, strict=True):
        o = np.argsort(sgn * points[:, depth], kind="stable")     # nearest drawn last
        sc = ax.scatter(points[o, i], points[o, j], c=np.clip(d[o], 0, dmax), s=1,
                        cmap="jet", vmin=0, vmax=dmax)
        ax.set_aspect("equal")
        ax.set_title(name)
    fig.colorbar(sc, ax=axes, label="distance to nearest GT point (m)")
    fig.suptitle(title)
    fig.savefig(path)
    plt.close(fig)


def _histogram_png(path: Path, d_acc: np.ndarray, d_comp: np.ndarray, edges: np.ndarray,
                   tau: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hmax = edges[-1]
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    for d, lab in ((d_acc, "reconstructed → GT"), (d_comp, "GT → reconstructed")):
        w = np.full(d.size, 100.0 / max(d.size, 1))
        ax.hist(np.clip(d, 0, hmax * (1 - 1e-9)), bins=edges, weights=w, histtype="step",
                lw=1.6, label=lab)
    ax.axvline(tau, color="k", ls="--", lw=1, label=f"τ = {tau:g} m")
    ax.set_xlabel("distance to nearest point (m); last bin includes larger")
    ax.set_ylabel("% of points")
    ax.set_title("Distance distribution (paper Fig. 10b)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _error_cloud(path: Path, points: np.ndarray, d: np.ndarray, dmax: float) -> None:
    """Reconstructed points coloured blue (small error) to red (>= dmax), paper Fig. 9c."""
    from matplotlib import colormaps

    col = colormaps["jet"](np.clip(d / dmax, 0, 1))[:, :3]
    pcd = _pcd(points)
    pcd.colors = o3d.utility.Vector3dVector(col)
    o3d.io.write_point_cloud(str(path), pcd)
