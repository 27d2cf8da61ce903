"""Which camera sees which surface sample: frustum, range, incidence and occlusion, batched.

Used by the viewpoint planner (coverage matrix for the selection) and by `skyplan coverage`
(reconstructability). Everything is vectorised over (view, sample) pairs; occlusion is one
batched Open3D ray cast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from skyplan.config import CameraConfig
from skyplan.formats.voxels import FREE
from skyplan.geometry.angles import direction_from_angles
from skyplan.geometry.jit import default_threads, nb


def camera_rotations(heading_deg: np.ndarray, pitch_deg: np.ndarray) -> np.ndarray:
    """``world_R_cam`` (V, 3, 3) for many cameras; same axes as ``angles.camera_rotation``."""
    h = np.radians(np.asarray(heading_deg, float))
    z = direction_from_angles(heading_deg, pitch_deg)
    x = np.stack([np.cos(h), -np.sin(h), np.zeros_like(h)], axis=-1)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def raycasting_scene(vertices: np.ndarray, triangles: np.ndarray
                     ) -> o3d.t.geometry.RaycastingScene:
    """Open3D ray-casting scene of one triangle mesh (the one builder every caster uses)."""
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
        out[s:s + chunk] = _t_hit(scene, rays.astype(np.float32))
    return out


def _t_hit(scene: o3d.t.geometry.RaycastingScene, rays: np.ndarray) -> np.ndarray:
    """Open3D's first-hit distances of float32 (N, 6) rays, on the process's thread share."""
    return scene.cast_rays(o3d.core.Tensor(rays), nthreads=default_threads())["t_hit"].numpy()


def first_hit_rays(scene: o3d.t.geometry.RaycastingScene, rays: np.ndarray,
                   chunk: int = 1 << 21) -> np.ndarray:
    """:func:`first_hit` of rays already packed as float32 (N, 6) (origin, direction)."""
    out = np.empty(len(rays), dtype=np.float64)
    for s in range(0, len(rays), chunk):
        out[s:s + chunk] = _t_hit(scene, rays[s:s + chunk])
    return out


@nb.njit(parallel=True, cache=True)
def _pair_ranges(cam, view, pts, smp):
    n = len(smp)
    out = np.empty(n)
    for i in nb.prange(n):
        c, p = view[i], smp[i]
        v0 = pts[p, 0] - cam[c, 0]
        v1 = pts[p, 1] - cam[c, 1]
        v2 = pts[p, 2] - cam[c, 2]
        out[i] = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    return out


def pair_ranges(cams: np.ndarray, view: np.ndarray, points: np.ndarray, sample: np.ndarray
                ) -> np.ndarray:
    """``np.linalg.norm(points[sample] - cams[view], axis=1)`` (the same float64 sums),
    without the (N, 3) temporaries."""
    return _pair_ranges(np.ascontiguousarray(cams, np.float64), np.asarray(view),
                        np.ascontiguousarray(points, np.float64), np.asarray(sample))


@nb.njit(parallel=True, cache=True)
def _pair_rays(cam, view, pts, smp, tol):
    """Float32 rays camera -> point of each (view, point) pair and the occlusion limits
    (range - ``tol``), with the float64 arithmetic of :func:`observations`' numpy form."""
    n = len(smp)
    rays = np.empty((n, 6), np.float32)
    lim = np.empty(n)
    for i in nb.prange(n):
        c, p = view[i], smp[i]
        v0 = pts[p, 0] - cam[c, 0]
        v1 = pts[p, 1] - cam[c, 1]
        v2 = pts[p, 2] - cam[c, 2]
        r = math.sqrt((v0 * v0 + v2 * v2) + v1 * v1)      # numpy's einsum pairs x and z
        rays[i, 0], rays[i, 1], rays[i, 2] = cam[c, 0], cam[c, 1], cam[c, 2]
        rays[i, 3], rays[i, 4], rays[i, 5] = v0 / r, v1 / r, v2 / r
        lim[i] = r - tol
    return rays, lim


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
    range_m: np.ndarray | None   # (None where built without geometry)
    cos_inc: np.ndarray | None   # cosine of the incidence angle (ray vs. surface normal)
    ray: np.ndarray | None       # unit vectors sample -> camera (N, 3)


def observations(cam_pos: np.ndarray, heading_deg: np.ndarray, pitch_deg: np.ndarray,
                 camera: CameraConfig, points: np.ndarray, normals: np.ndarray,
                 max_range: float, max_incidence_deg: float,
                 scene: o3d.t.geometry.RaycastingScene | None, occlusion_tol: float,
                 geometry: bool = True, chunk_pairs: int = 1 << 22) -> Pairs:
    """All (view, sample) pairs in frame, within range, below the incidence limit, unoccluded.

    Candidate pairs come from the compiled grid kernel
    (:func:`skyplan.geometry.selection.frustum_pairs`), a chunk of views at a time, and are
    ray cast in the same chunk, so memory stays at the kept pairs (int32 view and sample
    index; with ``geometry`` also range, incidence cosine and ray, float32).
    """
    from skyplan.geometry.selection import PointGrid, frustum_pairs

    cam_pos = np.asarray(cam_pos, float).reshape(-1, 3)
    pts = np.asarray(points, float)
    nrm = np.asarray(normals, float)
    R = camera_rotations(np.asarray(heading_deg, float), np.asarray(pitch_deg, float))
    cos_max = np.cos(np.radians(max_incidence_deg)) - 1e-9
    V = len(cam_pos)
    if V == 0 or len(pts) == 0:
        z = np.zeros(0)
        return Pairs(z.astype(np.int32), z.astype(np.int32), z, z, np.zeros((0, 3)))
    grid = PointGrid(pts, max(max_range / 2.0, 1e-3))
    parts = []
    step = max(1, V // 64)
    s = 0
    while s < V:
        e = min(V, s + step)
        off, smp = frustum_pairs(grid, nrm, cam_pos[s:e], R[s:e], camera.fx_px, camera.fy_px,
                                 camera.width_px, camera.height_px, max_range, cos_max)
        # adapt the chunk so a chunk holds about chunk_pairs candidate pairs
        step = int(max(1, min(V, (e - s) * chunk_pairs / max(len(smp), 1))))
        view = np.repeat(np.arange(s, e, dtype=np.int32), np.diff(off))
        s = e
        if len(smp) == 0:
            continue
        if not geometry:                 # the rays in compiled code, only the indices kept
            if scene is not None:
                rays, lim = _pair_rays(cam_pos, view, pts, smp, float(occlusion_tol))
                vis = first_hit_rays(scene, rays) >= lim
                del rays, lim
                view, smp = view[vis], smp[vis]
            parts.append((view, smp))
            continue
        v = pts[smp] - cam_pos[view]
        rng = np.sqrt(np.einsum("nc,nc->n", v, v))
        ray = -v / rng[:, None]
        if scene is not None:
            vis = first_hit(scene, cam_pos[view], -ray) >= rng - occlusion_tol
            view, smp, v, rng, ray = view[vis], smp[vis], v[vis], rng[vis], ray[vis]
        ci = np.einsum("nc,nc->n", ray, nrm[smp])
        parts.append((view, smp, rng.astype(np.float32), ci.astype(np.float32),
                      ray.astype(np.float32)))
    if not parts:
        z = np.zeros(0)
        return Pairs(z.astype(np.int32), z.astype(np.int32), z, z, np.zeros((0, 3)))
    cat = [np.concatenate(p) for p in zip(*parts, strict=True)]
    if not geometry:
        return Pairs(cat[0], cat[1], None, None, None)
    return Pairs(cat[0], cat[1], cat[2].astype(float), cat[3].astype(float),
                 cat[4].astype(float))


def any_seen(cams: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, camera, points: np.ndarray,
             normals: np.ndarray, max_range: float, max_incidence_deg: float, scene, tol: float,
             by_view: bool = False, chunk_pairs: int = 1 << 22) -> np.ndarray:
    """Per point (``by_view``: per view): whether some (view, point) pair of
    :func:`~skyplan.geometry.visibility.observations` exists — the same candidate pairs and
    the same occlusion test of each, but a point's (view's) further pairs are not ray cast
    once one is seen (a replan needs only which points the dropped views saw, and which
    views see a change)."""
    from skyplan.geometry.selection import PointGrid, frustum_pairs

    cams = np.asarray(cams, float).reshape(-1, 3)
    V, out = len(cams), np.zeros(len(cams) if by_view else len(points), bool)
    if V == 0 or len(points) == 0:
        return out
    R = camera_rotations(np.asarray(yaw, float), np.asarray(pitch, float))
    cos_max = np.cos(np.radians(max_incidence_deg)) - 1e-9
    pts = np.asarray(points, float)
    grid = PointGrid(pts, max(max_range / 2.0, 1e-3))
    s, step = 0, max(1, V // 64)
    while s < V:
        e = min(V, s + step)
        off, smp = frustum_pairs(grid, np.asarray(normals, float), cams[s:e], R[s:e],
                                 camera.fx_px, camera.fy_px, camera.width_px, camera.height_px,
                                 max_range, cos_max)
        step = int(max(1, min(V, (e - s) * chunk_pairs / max(len(smp), 1))))
        view = np.repeat(np.arange(s, e, dtype=np.int64), np.diff(off))
        s = e
        smp = smp.astype(np.int64)
        if by_view:                                     # the kernel lists pairs by view
            key, other = view, smp
        else:
            o = np.argsort(smp, kind="stable")
            key, other = smp[o], view[o]
        rank = np.arange(len(key)) - np.searchsorted(key, key)     # a pair's place in its key
        m = ~out[key]
        key, other, rank = key[m], other[m], rank[m]
        done, width = 0, 1
        while len(key):          # each unseen key's next 1, 2, 4, ... pairs (few rounds)
            t = rank < done + width
            k, w = key[t], other[t]
            vi, si = (k, w) if by_view else (w, k)
            if scene is None:
                vis = np.ones(len(k), bool)
            else:
                v = pts[si] - cams[vi]
                rng = np.sqrt(np.einsum("nc,nc->n", v, v))
                ray = -v / rng[:, None]
                vis = first_hit(scene, cams[vi], -ray) >= rng - tol
            out[k[vis]] = True
            m = ~t & ~out[key]
            key, other, rank = key[m], other[m], rank[m]
            done, width = done + width, 2 * width
    return out


def cone_directions(normals: np.ndarray, half_angle_deg: float, n: int) -> np.ndarray:
    """``n`` unit directions (M, n, 3) evenly spread (Fibonacci) in the cone of half angle
    ``half_angle_deg`` around each normal."""
    i = np.arange(n) + 0.5
    cos_t = 1.0 - i / n * (1.0 - np.cos(np.radians(half_angle_deg)))
    sin_t = np.sqrt(np.maximum(1.0 - cos_t**2, 0.0))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)   # (n, 3)
    nz = np.asarray(normals, float)
    ref = np.where((np.abs(nz[:, 2]) < 0.9)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    e1 = np.cross(ref, nz)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(nz, e1)
    return (local[None, :, 0, None] * e1[:, None] + local[None, :, 1, None] * e2[:, None]
            + local[None, :, 2, None] * nz[:, None])


def probe_poses(points: np.ndarray, normals: np.ndarray, vm, scene, cfg, n_dirs: int = 128,
                n_ranges: int = 8, chunk: int = 2048
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every *valid pose* of a dense probe set around each point (the geometric ceiling).

    Probes: ``n_dirs`` directions in the incidence cone around the normal, and along each
    direction ``n_ranges`` ranges spread geometrically over the part of [safety distance +
    one voxel, GSD-limit range] that the altitude limits leave (so an underside's probes
    crowd the short ranges where a camera can still be above the floor). A probe camera is
    valid when it is in known-free space with the safety clearance, within the altitude
    limits, its ray to the point rises or falls within the gimbal range widened by the
    off-axis margin of ``aim_frame_frac`` (``offaxis_aim``), and nothing on ``scene``
    blocks the ray. Returns (point index, camera position, unit ray camera -> point) of the
    valid probes, ordered by point.
    """
    from skyplan.geometry.angles import angles_from_direction

    pl, dr, vc, cam = cfg.planning, cfg.drone, cfg.viewpoints, cfg.camera
    d_lim = pl.gsd_max_factor * cam.distance_for_gsd(pl.gsd_m)
    # one voxel beyond the safety distance: the ESDF's interpolated clearance is only
    # voxel-accurate, and a probe at exactly the safety distance from its own target would
    # sit on that error
    lo = dr.safety_distance_m + vm.voxel_size
    hi = max(0.999 * d_lim, lo)                                   # (just inside the GSD)
    frac = (np.arange(n_ranges) + 0.5) / n_ranges if n_ranges > 1 else np.array([0.0])
    margin = (np.degrees(np.arctan(vc.aim_frame_frac * np.tan(0.5 * cam.vfov_rad)))
              if vc.offaxis_aim else 0.0)
    out_i, out_c, out_r = [], [], []
    pts = np.asarray(points, float)
    for s in range(0, len(pts), chunk):
        p, n = pts[s:s + chunk], np.asarray(normals[s:s + chunk], float)
        dirs = cone_directions(n, pl.incidence_max_deg - 1e-6, n_dirs).reshape(-1, 3)
        idx = np.repeat(np.arange(s, s + len(p)), n_dirs)
        _, pitch = angles_from_direction(-dirs)
        dz = dirs[:, 2]
        pz = pts[idx, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            r_alt = np.where(dz < 0, (pz - dr.min_altitude_m) / -dz,
                             np.where(dz > 0, (dr.max_altitude_m - pz) / dz, np.inf))
        r_hi = np.minimum(hi, r_alt)
        ok_dir = ((r_hi >= lo) & (pitch >= dr.gimbal_pitch_min_deg - margin)
                  & (pitch <= dr.gimbal_pitch_max_deg + margin))
        j = np.flatnonzero(ok_dir)
        if len(j) == 0:
            continue
        # (len(j), n_ranges) ranges, geometric over each direction's own interval
        r = lo * (r_hi[j, None] / lo) ** frac[None, :]
        jj = np.repeat(j, n_ranges)
        rr = r.ravel()
        d = dirs[jj]
        c = pts[idx[jj]] + rr[:, None] * d
        # half a voxel of margin on the interpolated ESDF: a dense probe finds exactly the
        # places where its error decides (measured: 1.45 m true for 1.5 m in the ESDF)
        ok = ((c[:, 2] >= dr.min_altitude_m) & (c[:, 2] <= dr.max_altitude_m))
        k = np.flatnonzero(ok)
        ok[k] = ((vm.state_at(c[k]) == FREE)
                 & (vm.clearance(c[k]) >= dr.safety_distance_m + 0.5 * vm.voxel_size))
        k = np.flatnonzero(ok)
        if scene is not None and len(k):
            eps = 1e-3 * rr[k] + 1e-3
            hit = first_hit(scene, pts[idx[jj[k]]] + eps[:, None] * d[k], d[k])
            ok[k] = hit >= rr[k] - eps - 1e-3
        k = np.flatnonzero(ok)
        out_i.append(idx[jj[k]])
        out_c.append(c[k])
        out_r.append(-d[k])
    if not out_i:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(out_i), np.concatenate(out_c), np.concatenate(out_r)


def surface_distance(scene: o3d.t.geometry.RaycastingScene, points: np.ndarray) -> np.ndarray:
    """Unsigned distance from each point to the scene's triangles."""
    pts = np.atleast_2d(np.asarray(points, np.float32))
    if len(pts) == 0:
        return np.zeros(0)
    return scene.compute_distance(o3d.core.Tensor(pts)).numpy().astype(float)
