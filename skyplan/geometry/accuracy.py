"""Accuracy and completeness of a reconstruction against the ground truth (paper §5.2, steps 1
and 5): Monte Carlo samples of the GT mesh, nearest-neighbour distances both ways, accuracy,
completeness and F-score at tau (Tanks and Temples), per region."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from skyplan.errors import InputError
from skyplan.geometry.registration import voxel_filter
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.geometry.visibility import raycasting_scene


@dataclass
class GroundSamples:
    """Voxel-filtered GT samples with their normals and triangle ids."""

    points: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray
    n_drawn: int  # before the voxel filter
    area_m2: float


def gt_samples(vertices: np.ndarray, triangles: np.ndarray, voxel: float,
               per_voxel: float, max_samples: int, seed: int) -> GroundSamples:
    """Area-proportional samples of the GT mesh (``per_voxel`` per voxel face, at most
    ``max_samples``), one kept per voxel."""
    v, t = np.asarray(vertices, float), np.asarray(triangles, np.int64)
    area = float(0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]),
                                      axis=1).sum())
    if area <= 0:
        raise InputError("ground-truth mesh has zero area", None, "reinstall the scene")
    n = int(min(max_samples, max(1000, area / voxel**2 * per_voxel)))
    pts, tri, nrm, _ = sample_mesh_area(v, t, n, seed)
    keep = voxel_filter(pts, voxel)
    return GroundSamples(pts[keep], nrm[keep], tri[keep], n, area)


@dataclass
class Distances:
    accuracy: np.ndarray  # reconstructed -> nearest GT sample
    nearest: np.ndarray  # index of that GT sample
    completeness: np.ndarray  # GT sample -> nearest reconstructed point
    mesh: np.ndarray  # reconstructed -> GT mesh (exact point-to-triangle)


def distances(gt: np.ndarray, recon: np.ndarray, vertices: np.ndarray,
              triangles: np.ndarray) -> Distances:
    d_acc, nn = cKDTree(gt).query(recon, workers=2)
    d_comp, _ = cKDTree(recon).query(gt, workers=2)
    import open3d as o3d

    scene = raycasting_scene(vertices, triangles)
    d_mesh = scene.compute_distance(o3d.core.Tensor(recon.astype(np.float32))).numpy()
    return Distances(d_acc, nn, d_comp, d_mesh)


def per_region_scores(gt_labels: np.ndarray, names: list[str], d: Distances, tau: float,
                      predicted: dict | None) -> dict[str, Any]:
    """Completeness, accuracy, errors and F-score per GT region (a reconstructed point belongs
    to the region of its nearest GT sample), beside the predicted coverage of that region."""
    rec_labels = gt_labels[d.nearest]
    out: dict[str, Any] = {}
    for k in np.unique(gt_labels):
        name = names[k] if 0 <= k < len(names) else str(int(k))
        g, r = gt_labels == k, rec_labels == k
        e = d.accuracy[r]
        entry = {"gt_points": int(g.sum()), "recon_points": int(r.sum()),
                 "completeness": float((d.completeness[g] <= tau).mean()),
                 "accuracy": float((e <= tau).mean()) if r.any() else None,
                 "error_median_m": float(np.median(e)) if r.any() else None,
                 "error_mean_m": float(e.mean()) if r.any() else None}
        entry["fscore"] = fscore(entry["accuracy"] or 0.0, entry["completeness"])
        pr = (predicted or {}).get("per_region", {}).get(name)
        if pr:
            entry["predicted_frac_ge1"] = pr.get("frac_ge1")
            entry["predicted_frac_ge3"] = pr.get("frac_ge3")
        out[name] = entry
    return out


def structure_scores(gt_labels: np.ndarray, names: list[str], d: Distances, tau: float,
                     ground: tuple[str, ...] = ("ground",)) -> dict[str, Any] | None:
    """Accuracy, completeness and F-score over the structure alone: every GT region but the
    ground (a reconstructed point belongs to the region of its nearest GT sample, as in
    :func:`per_region_scores`). On a site whose ground slab holds most of the GT area, the
    whole-scene score is set by the ground, which every plan sees; this one scores what the
    plan is for. ``None`` when the scene has no structure label."""
    ground_ids = [i for i, nm in enumerate(names) if nm in ground]
    g = ~np.isin(gt_labels, ground_ids)
    if not g.any():
        return None
    r = g[d.nearest]
    acc = float((d.accuracy[r] <= tau).mean()) if r.any() else 0.0
    comp = float((d.completeness[g] <= tau).mean())
    return {"regions": sorted({names[k] for k in np.unique(gt_labels[g]) if k < len(names)}),
            "gt_points": int(g.sum()), "recon_points": int(r.sum()),
            "accuracy": acc, "completeness": comp, "fscore": fscore(acc, comp)}


def distance_stats(d: np.ndarray) -> dict[str, float]:
    if d.size == 0:
        return {"mean_m": float("nan")}
    q = np.percentile(d, [25, 50, 75, 90, 95, 99])
    return {"mean_m": float(d.mean()), "median_m": float(q[1]), "p25_m": float(q[0]),
            "p75_m": float(q[2]), "p90_m": float(q[3]), "p95_m": float(q[4]),
            "p99_m": float(q[5]), "max_m": float(d.max()), "rms_m": float(np.sqrt((d**2).mean()))}


def fscore(acc: float, comp: float) -> float:
    return 0.0 if acc + comp <= 0 else 2 * acc * comp / (acc + comp)
