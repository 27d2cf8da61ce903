"""Independent per-point view counts: frustum, range (GSD), incidence and occlusion.

A simple, independent visibility count used by `skyplan compare` for its coverage heat-maps
and by the tests to check coverage claims; the coverage *numbers* of the pipeline come from
``skyplan.steps.coverage`` (paper §3.2).
"""

from __future__ import annotations

import numpy as np

from skyplan.geometry.angles import camera_rotation


def view_counts(points: np.ndarray, normals: np.ndarray, positions: np.ndarray,
                headings: np.ndarray, pitches: np.ndarray, fx: float, fy: float, width: int,
                height: int, max_distance_m: float, incidence_max_deg: float, scene,
                two_sided: bool = True) -> np.ndarray:
    """Number of cameras that see each point (in the image, within range and incidence, and
    not occluded by the open3d RaycastingScene ``scene``)."""
    import open3d as o3d

    points = np.asarray(points, float)
    counts = np.zeros(len(points), np.int32)
    cos_max = np.cos(np.radians(incidence_max_deg))
    cx, cy = 0.5 * width, 0.5 * height
    for pos, hd, pt in zip(np.asarray(positions, float), headings, pitches, strict=True):
        R = camera_rotation(float(hd), float(pt))
        rel = points - pos
        dist = np.linalg.norm(rel, axis=1)
        pc = rel @ R  # camera coordinates (x right, y down, z forward)
        z = pc[:, 2]
        ok = (z > 1e-6) & (dist <= max_distance_m)
        u = fx * pc[:, 0] / np.where(ok, z, 1.0) + cx
        v = fy * pc[:, 1] / np.where(ok, z, 1.0) + cy
        ok &= (u >= 0) & (u < width) & (v >= 0) & (v < height)
        cosi = -np.einsum("ij,ij->i", rel, normals) / np.maximum(dist, 1e-12)
        ok &= (np.abs(cosi) if two_sided else cosi) >= cos_max
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            continue
        dirs = rel[idx] / dist[idx, None]
        rays = np.hstack([np.tile(pos, (len(idx), 1)), dirs]).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        seen = t >= dist[idx] - 1e-3 - 1e-4 * dist[idx]
        counts[idx[seen]] += 1
    return counts
