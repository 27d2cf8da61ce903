"""Which camera sees which surface sample: frustum, range, incidence and occlusion, batched.

Used by the viewpoint planner (coverage matrix for the selection) and by `skyplan coverage`
(reconstructability). Everything is vectorised over (view, sample) pairs; occlusion is one
batched Open3D ray cast.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from skyplan.config import CameraConfig
from skyplan.geometry.angles import direction_from_angles


def camera_rotations(heading_deg: np.ndarray, pitch_deg: np.ndarray) -> np.ndarray:
    """``world_R_cam`` (V, 3, 3) for many cameras; same axes as ``angles.camera_rotation``."""
    h = np.radians(np.asarray(heading_deg, float))
    z = direction_from_angles(heading_deg, pitch_deg)
    x = np.stack([np.cos(h), -np.sin(h), np.zeros_like(h)], axis=-1)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def raycasting_scene(vertices: np.ndarray, triangles: np.ndarray
                     ) -> o3d.t.geometry.RaycastingScene:
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                     o3d.core.Tensor(np.asarray(triangles, np.uint32)))
    return sc


def first_hit(scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray, dirs: np.ndarray,
              chunk: int = 1 << 21) -> np.ndarray:
    """Distance to the first hit along each unit ray (inf where none)."""
    out = np.empty(len(origins), dtype=np.float64)
    for s in range(0, len(origins), chunk):
        rays = np.concatenate([origins[s:s + chunk], dirs[s:s + chunk]], axis=1)
        res = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)), nthreads=0)
        out[s:s + chunk] = res["t_hit"].numpy()
    return out


def line_of_sight(scene: o3d.t.geometry.RaycastingScene | None, cams: np.ndarray,
                  targets: np.ndarray, tol: float) -> np.ndarray:
    """True where nothing is hit between each camera and its target (within ``tol``)."""
    if scene is None or len(cams) == 0:
        return np.ones(len(cams), bool)
    v = targets - cams
    rng = np.linalg.norm(v, axis=1)
    d = v / np.maximum(rng, 1e-12)[:, None]
    return first_hit(scene, cams, d) >= rng - tol


@dataclass
class Pairs:
    """Observations: view ``view[i]`` sees sample ``sample[i]`` at ``range_m[i]``."""

    view: np.ndarray
    sample: np.ndarray
    range_m: np.ndarray
    cos_inc: np.ndarray      # cosine of the incidence angle (ray vs. surface normal)
    ray: np.ndarray          # unit vectors sample -> camera (N, 3)


def observations(cam_pos: np.ndarray, heading_deg: np.ndarray, pitch_deg: np.ndarray,
                 camera: CameraConfig, points: np.ndarray, normals: np.ndarray,
                 max_range: float, max_incidence_deg: float,
                 scene: o3d.t.geometry.RaycastingScene | None, occlusion_tol: float,
                 tree: cKDTree | None = None, chunk_views: int = 4096) -> Pairs:
    """All (view, sample) pairs in frame, within range, below the incidence limit, unoccluded."""
    cam_pos = np.asarray(cam_pos, float).reshape(-1, 3)
    pts = np.asarray(points, float)
    tree = tree or cKDTree(pts)
    R = camera_rotations(np.asarray(heading_deg, float), np.asarray(pitch_deg, float))
    fx, fy = camera.fx_px, camera.fy_px
    cx, cy = 0.5 * camera.width_px, 0.5 * camera.height_px
    cos_max = np.cos(np.radians(max_incidence_deg)) - 1e-9
    X, Y, Z = (np.ascontiguousarray(R[:, :, i]) for i in range(3))
    # cheap cone pre-test: inside the cone through the image corners
    cos_diag = 1.0 / np.sqrt(1.0 + (cx / fx) ** 2 + (cy / fy) ** 2) - 1e-9
    parts = []
    for s in range(0, len(cam_pos), chunk_views):
        cp = cam_pos[s:s + chunk_views]
        # the smallest ball around the frustum cone (tip at the camera, slant length range)
        a = max_range / (2.0 * cos_diag)
        if a < max_range:
            lists = tree.query_ball_point(cp + a * Z[s:s + chunk_views], a * (1 + 1e-9),
                                          workers=-1)
        else:
            lists = tree.query_ball_point(cp, max_range, workers=-1)
        lens = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
        total = int(lens.sum())
        if total == 0:
            continue
        view = np.repeat(np.arange(s, s + len(cp)), lens)
        smp = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=total)
        v = pts[smp] - cam_pos[view]
        rng = np.sqrt(np.einsum("nc,nc->n", v, v))
        zc = np.einsum("nc,nc->n", v, Z[view])
        ci = -np.einsum("nc,nc->n", v, normals[smp]) / np.maximum(rng, 1e-12)
        ok = (zc >= cos_diag * rng) & (zc > 1e-6) & (ci >= cos_max) & (rng <= max_range)
        view, smp, v, rng, zc, ci = view[ok], smp[ok], v[ok], rng[ok], zc[ok], ci[ok]
        u = fx * np.einsum("nc,nc->n", v, X[view]) / zc + cx
        w = fy * np.einsum("nc,nc->n", v, Y[view]) / zc + cy
        ok = (u >= 0) & (u < camera.width_px) & (w >= 0) & (w < camera.height_px)
        view, smp, v, rng, ci = view[ok], smp[ok], v[ok], rng[ok], ci[ok]
        ray = -v / np.maximum(rng, 1e-12)[:, None]
        if scene is not None and len(view):
            hit = first_hit(scene, cam_pos[view], -ray)
            vis = hit >= rng - occlusion_tol
            view, smp, rng, ci, ray = view[vis], smp[vis], rng[vis], ci[vis], ray[vis]
        parts.append((view, smp, rng, ci, ray))
    if not parts:
        z = np.zeros(0)
        return Pairs(z.astype(np.int64), z.astype(np.int64), z, z, np.zeros((0, 3)))
    cat = [np.concatenate(p) for p in zip(*parts, strict=True)]
    return Pairs(cat[0], cat[1], cat[2], cat[3], cat[4])
