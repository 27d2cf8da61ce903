"""Registration of a reconstructed point cloud to the ground truth (paper §5.2, steps 2-4):
voxel filter, FPFH features + RANSAC when the model is not geo-registered (after a scale
normalisation: an unregistered SfM model has no metric scale), then ICP (point-to-plane on
the GT normals, with scale when not geo-registered)."""

from __future__ import annotations

from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from skyplan.config import SkyplanConfig


def voxel_filter(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices keeping one point (the first) per voxel of size ``voxel``."""
    keys = np.floor(np.asarray(points) / voxel).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    return np.sort(idx)


def to_point_cloud(points: np.ndarray, normals: np.ndarray | None = None
                   ) -> o3d.geometry.PointCloud:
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
    tgt = to_point_cloud(gt, gt_normals)
    icp_dist = ev.icp_max_distance_m or 3.0 * voxel
    if georegistered:
        overlap = o3d.pipelines.registration.evaluate_registration(
            to_point_cloud(recon), tgt, icp_dist, np.eye(4)).fitness
        if overlap < 0.2:  # said geo-registered, but it is not in the GT frame: register
            georegistered = False
            info["geo_overlap_fitness"] = float(overlap)
    if not georegistered:
        s = _robust_extent(gt) / max(_robust_extent(recon), 1e-12)
        c_r, c_g = np.median(recon, axis=0), np.median(gt, axis=0)
        T0 = np.eye(4)
        T0[:3, :3] *= s
        T0[:3, 3] = c_g - s * c_r
        src = to_point_cloud(recon)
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
    src = to_point_cloud(recon)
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
