"""`skyplan evaluate`: the reconstructed model against the ground truth (paper §5.2 protocol;
the pieces are :mod:`skyplan.geometry.accuracy` and :mod:`skyplan.geometry.registration`).

1. Monte Carlo sampling of the GT mesh (area-proportional systematic allocation to triangles,
   uniform barycentric points; each sample keeps its triangle id, so region labels and normals
   carry over).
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

from skyplan.config import SkyplanConfig
from skyplan.config.evaluate import EvaluateConfig
from skyplan.errors import InputError
from skyplan.formats.meshes import read_points
from skyplan.geometry.accuracy import (
    Distances,
    GroundSamples,
    distance_stats,
    distances,
    fscore,
    gt_samples,
    per_region_scores,
    structure_scores,
)
from skyplan.geometry.registration import register, to_point_cloud, voxel_filter
from skyplan.pipeline import record
from skyplan.scenes import Scene, load_scene
from skyplan.ui import phase
from skyplan.workspace import Workspace, atomic_dir, read_json, write_json


@dataclass
class EvalResult:
    report: dict[str, Any] = field(default_factory=dict)


def run(ws: Workspace, cfg: SkyplanConfig) -> EvalResult:
    """Score the dense (``WS/sfm/dense.ply``) or sparse (``points.ply``) model against
    ``WS/scene/gt_mesh.ply`` into ``WS/eval/``."""
    started = time.time()
    ev = cfg.evaluate
    scene, model, recon_raw, sfm = _load(ws, ev.model)
    F, labels, excluded = _kept_triangles(scene, ev)
    phase("sampling the ground truth")
    gt = gt_samples(scene.vertices, F, ev.voxel_m, ev.gt_samples_per_voxel, ev.max_gt_samples,
                    int(cfg.seed))
    recon = recon_raw[voxel_filter(recon_raw, ev.voxel_m)]
    geo = bool(sfm.get("georegistered", False))
    phase("registering" if geo else "registering (FPFH + RANSAC, then ICP)")
    T, reg_info = register(recon, gt.points, gt.normals, geo, cfg)
    recon_t = recon @ T[:3, :3].T + T[:3, 3]
    phase("distances")
    d = distances(gt.points, recon_t, scene.vertices, F)
    coverage = read_json(ws.coverage_report, "coverage report") \
        if ws.coverage_report.exists() else None
    cov_gt = (coverage or {}).get("surfaces", {}).get("gt") if coverage else None
    per_region = per_region_scores(labels[gt.triangles], list(scene.label_names), d,
                                   ev.threshold_m, cov_gt)
    structure = structure_scores(labels[gt.triangles], list(scene.label_names), d,
                                 ev.threshold_m)
    report = _report(ev, d, gt, sfm, model, geo, reg_info, per_region, cov_gt,
                     {"recon_raw": int(len(recon_raw)), "recon_voxel": int(len(recon))},
                     excluded)
    report["structure"] = structure
    edges = np.asarray(report["histogram"]["bin_edges_m"])
    with atomic_dir(ws.eval_dir) as tmp:
        write_json(tmp / ws.eval_report.name, _finite(report))
        _histogram_png(tmp / ws.eval_histogram.name, d.accuracy, d.completeness, edges,
                       ev.threshold_m)
        _error_cloud(tmp / ws.eval_error_cloud.name, recon_t, d.accuracy, float(edges[-1]))
        _error_cloud_png(tmp / ws.eval_error_png.name, recon_t, d.accuracy, float(edges[-1]),
                         f"{model[1]} model: distance to GT (paper Fig. 9c)")
    record(ws, "evaluate", cfg, started, inputs=[ws.gt_mesh, ws.gt_labels, ws.scene_info,
                                                  model[0], ws.sfm_report, ws.coverage_report])
    return EvalResult(report=report)


def _load(ws: Workspace, which: str) -> tuple[Scene, tuple[Path, str], np.ndarray, dict]:
    """The GT scene, the scored model (path, kind), its points and the SfM report."""
    if not ws.gt_mesh.exists():
        raise InputError("no ground truth to evaluate against", str(ws.gt_mesh),
                         "evaluate needs a synthetic scene (skyplan init --scene NAME)")
    model = scored_model(ws, which)
    scene = load_scene(ws)
    recon = np.asarray(read_points(model[0], f"reconstructed {model[1]} point cloud",
                                   "rerun `skyplan reconstruct`").points)
    if len(recon) < 10:
        raise InputError(f"only {len(recon)} reconstructed points", str(model[0]),
                         "rerun `skyplan reconstruct` with more images")
    sfm = read_json(ws.sfm_report, "SfM report") if ws.sfm_report.exists() else {}
    return scene, model, recon, sfm


def _kept_triangles(scene: Scene, ev: EvaluateConfig) -> tuple[np.ndarray, np.ndarray, list]:
    """GT triangles and labels outside ``evaluate.exclude_regions``, and the regions excluded."""
    names = list(scene.label_names)
    excluded = [nm for nm in ev.exclude_regions if nm in names]
    F, labels = np.asarray(scene.triangles, np.int64), np.asarray(scene.labels)
    if excluded:
        keep = ~np.isin(labels, [names.index(nm) for nm in excluded])
        if not keep.any():
            raise InputError("every ground-truth triangle is in an excluded region",
                             "evaluate.exclude_regions", "exclude fewer regions")
        F, labels = F[keep], labels[keep]
    return F, labels, excluded


def _report(ev: EvaluateConfig, d: Distances, gt: GroundSamples, sfm: dict,
            model: tuple[Path, str], geo: bool,
            reg_info: dict, per_region: dict, cov_gt: dict | None, points: dict,
            excluded: list) -> dict[str, Any]:
    tau = ev.threshold_m
    hmax = ev.histogram_max_m or 5.0 * tau
    edges = np.linspace(0.0, hmax, ev.histogram_bins + 1)
    counts, _ = np.histogram(np.clip(d.accuracy, 0, hmax * (1 - 1e-9)), bins=edges)
    counts_c, _ = np.histogram(np.clip(d.completeness, 0, hmax * (1 - 1e-9)), bins=edges)
    acc = float((d.accuracy <= tau).mean())
    comp = float((d.completeness <= tau).mean())
    st = distance_stats(d.accuracy)
    return {
        "protocol": "paper §5.2: Monte Carlo GT sampling, voxel filter, "
                    + ("ICP" if geo else "FPFH+RANSAC then ICP") + ", nearest-neighbour distances",
        "tau_m": tau, "voxel_m": ev.voxel_m,
        "error_mean_m": st["mean_m"], "error_median_m": st["median_m"],
        "error_p90_m": st["p90_m"], "error": st,
        "accuracy": acc, "completeness": comp, "fscore": fscore(acc, comp),
        "completeness_error": distance_stats(d.completeness),
        "point_to_mesh": {**distance_stats(d.mesh), "accuracy": float((d.mesh <= tau).mean())},
        "registered_images": sfm.get("registered_images"),
        "captured_images": sfm.get("captured_images"),
        "mean_reprojection_error_px": sfm.get("mean_reprojection_error_px"),
        "model": model[1], "model_ply": model[0].name,
        "dense": sfm.get("dense"), "georegistered": geo,
        "points": {**points, "gt_samples": gt.n_drawn, "gt_voxel": int(len(gt.points))},
        "gt_area_m2": gt.area_m2, "excluded_regions": excluded,
        "registration": reg_info,
        "per_region": per_region,
        "histogram": {"bin_edges_m": [float(x) for x in edges], "counts": counts.tolist(),
                      "completeness_counts": counts_c.tolist(),
                      "last_bin_includes_larger": True},
        "predicted_coverage": None if cov_gt is None else {
            k: cov_gt.get(k) for k in ("frac_ge1", "frac_ge3", "frac_h_ge3")},
    }


def _finite(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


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
    pcd = to_point_cloud(points)
    pcd.colors = o3d.utility.Vector3dVector(col)
    o3d.io.write_point_cloud(str(path), pcd)
