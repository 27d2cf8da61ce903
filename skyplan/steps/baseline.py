"""`skyplan baseline`: traditional flight patterns written as ``WS/viewpoints.json``.

Patterns: ``lawnmower`` (QGroundControl Survey nadir grid), ``double-grid`` (Pix4Dcapture,
two crossed grids with a tilted camera), ``oblique`` (DJI smart oblique: one nadir route and
four 45-degree routes looking N/E/S/W) and ``orbit`` (Pix4D circular missions). The scene's
footprint, roof height and obstacle distances come from the fused voxel map when present,
else from the ground-truth mesh (``baseline.geometry`` chooses). Poses closer than the safety
distance to the scene, outside the altitude limits, or beyond the gimbal's pitch range are
dropped and counted — never silently. The output has the planner's format (``source`` = the
pattern name) so assign, route, export, capture, reconstruct and evaluate run unchanged.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InfeasibleError, InputError
from skyplan.formats.meshes import read_mesh as read_checked_mesh
from skyplan.formats.viewpoints import Viewpoint, ViewpointSet
from skyplan.geometry import patterns as pat
from skyplan.geometry.angles import direction_from_angles
from skyplan.geometry.visibility import first_hit, raycasting_scene, surface_distance
from skyplan.manifest import read_manifest
from skyplan.pipeline import record
from skyplan.workspace import Workspace

PATTERNS = ("lawnmower", "double-grid", "oblique", "orbit")
GROUND_Z = 0.0  # the scene contract puts the ground at z = 0 (ENU origin on the ground)


@dataclass
class SceneGeometry:
    """What a baseline needs to know of the scene: footprint, heights, distances, ray hits."""

    source: str  # "voxels" or "gt"
    footprint_min: np.ndarray  # (2,) x, y of the structure's bounding box
    footprint_max: np.ndarray
    top_z: float  # highest structure point (roof top)
    ground_z: float
    clearance: Callable[[np.ndarray], np.ndarray]  # (N,3) -> distance to obstacles (m)
    cast: Callable[[np.ndarray, np.ndarray], np.ndarray]  # origins, unit dirs -> t (inf: miss)
    inputs: list[Path] = field(default_factory=list)
    notes: dict = field(default_factory=dict)


def read_mesh(path: Path, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a PLY mesh, checked."""
    return read_checked_mesh(path, what, "rewrite the mesh")


def _structure_box(points: np.ndarray, thr: float, where: str) -> tuple[np.ndarray, ...]:
    high = points[points[:, 2] > GROUND_Z + thr]
    if len(high) == 0:
        raise InputError(f"no scene structure higher than {thr} m above the ground", where,
                         "check the scene, or lower baseline.ground_threshold_m")
    return high[:, :2].min(axis=0), high[:, :2].max(axis=0), float(high[:, 2].max())


def geometry_from_mesh(vertices: np.ndarray, triangles: np.ndarray, thr: float,
                       where: str = "mesh") -> SceneGeometry:
    """Scene geometry from a triangle mesh (ground-truth or fused)."""
    tri_top = vertices[triangles].max(axis=1)[:, 2]
    struct_v = vertices[np.unique(triangles[tri_top > GROUND_Z + thr])]
    lo, hi, top = _structure_box(struct_v if len(struct_v) else vertices, thr, where)
    scene = raycasting_scene(vertices, triangles)
    return SceneGeometry(source="gt", footprint_min=lo, footprint_max=hi, top_z=top,
                         ground_z=GROUND_Z, clearance=partial(surface_distance, scene),
                         cast=partial(first_hit, scene))


def _structure_voxels(vm, occ_mask: np.ndarray, thr: float) -> tuple[np.ndarray, int]:
    """Centres of the occupied voxels above the ground threshold that form the scene's
    structure: 26-connected clusters of at least 1 % of the largest (and 8 voxels); smaller
    clusters are fusion noise (stray depth far from the scan) and would inflate the footprint.
    Returns the centres and the number of stray voxels left out."""
    from scipy import ndimage

    z = vm.origin[2] + np.arange(vm.shape[2]) * vm.voxel_size
    high = occ_mask & (z > GROUND_Z + thr)[None, None, :]
    lab, n = ndimage.label(high, structure=np.ones((3, 3, 3), bool))
    if n == 0:
        return np.zeros((0, 3)), 0
    sizes = np.bincount(lab.ravel())[1:]
    keep = np.flatnonzero(sizes >= max(8, 0.01 * sizes.max())) + 1
    mask = np.isin(lab, keep)
    return vm.centers(np.argwhere(mask)), int(high.sum() - mask.sum())


def _voxel_geometry(ws: Workspace, thr: float) -> SceneGeometry:
    from scipy.spatial import cKDTree

    from skyplan.formats.voxels import OCCUPIED

    vm = ws.load_voxel_map()
    occ_mask = vm.state == OCCUPIED
    occ = vm.centers(np.argwhere(occ_mask))
    if len(occ) == 0:
        raise InputError("occupancy grid has no occupied voxel", str(ws.occupancy),
                         "rerun `skyplan fuse` on a scan that sees the scene")
    half = 0.5 * vm.voxel_size
    struct, stray = _structure_voxels(vm, occ_mask, thr)
    lo, hi, top = _structure_box(struct if len(struct) else occ, thr, str(ws.occupancy))
    tree = cKDTree(occ)
    glo, ghi = vm.bounds

    def clearance(points: np.ndarray) -> np.ndarray:
        pts = np.atleast_2d(np.asarray(points, float))
        out = vm.clearance(pts)
        # Outside the mapped volume the only known obstacles are the mapped ones: baselines
        # fly above the scan like real surveys fly over unmapped ground (counted in meta).
        outside = np.any((pts < glo) | (pts > ghi), axis=1)
        if outside.any():
            out[outside] = tree.query(pts[outside])[0] - half
        return out

    inputs = [ws.occupancy]
    if ws.voxel_mesh.exists():
        cast = partial(first_hit, raycasting_scene(*read_mesh(ws.voxel_mesh, "fused mesh")))
        inputs.append(ws.voxel_mesh)
    else:
        def cast(origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:  # sphere tracing
            o, d = np.atleast_2d(origins), np.atleast_2d(dirs)
            t = np.zeros(len(o))
            hit = np.zeros(len(o), bool)
            for _ in range(256):
                dist = tree.query(o + t[:, None] * d)[0] - half
                hit |= dist < 0.5 * vm.voxel_size
                t = np.where(hit, t, t + np.maximum(dist, 0.5 * vm.voxel_size))
                if hit.all() or (t > 1e3).all():
                    break
            return np.where(hit, t, np.inf)

    return SceneGeometry(source="voxels", footprint_min=lo - half, footprint_max=hi + half,
                         top_z=top + half, ground_z=GROUND_Z, clearance=clearance, cast=cast,
                         inputs=inputs, notes={"grid_min": glo.tolist(), "grid_max": ghi.tolist(),
                                               "stray_voxels_ignored": stray})


def load_geometry(ws: Workspace, cfg: SkyplanConfig) -> SceneGeometry:
    """The voxel map when present (or asked for), else the ground-truth mesh."""
    mode = cfg.baseline.geometry
    thr = cfg.baseline.ground_threshold_m
    if mode == "voxels" or (mode == "auto" and ws.occupancy.exists()):
        return _voxel_geometry(ws, thr)
    if ws.gt_mesh.exists():
        geo = geometry_from_mesh(*read_mesh(ws.gt_mesh, "ground-truth mesh"), thr,
                                 str(ws.gt_mesh))
        geo.inputs = [ws.gt_mesh]
        return geo
    raise InputError("no scene geometry (neither voxels/occupancy.npz nor scene/gt_mesh.ply)",
                     str(ws.root), "run `skyplan fuse`, or create the workspace with a scene")


@dataclass
class BaselineResult:
    pattern: str
    n_viewpoints: int
    n_generated: int
    dropped: dict[str, int]
    geometry: str
    distance_m: float
    path: Path


def _auto_heading(lo: np.ndarray, hi: np.ndarray) -> float:
    ext = hi - lo
    return 0.0 if ext[1] >= ext[0] else 90.0


def generate(pattern: str, geo: SceneGeometry, cfg: SkyplanConfig) -> pat.PatternPoses:
    """Poses of a pattern over the scene (before the safety / altitude / gimbal filter)."""
    cam, bl, pl = cfg.camera, cfg.baseline, cfg.planning
    d = cam.distance_for_gsd(pl.gsd_m)
    wh = pat.image_footprint(d, cam.sensor_width_mm, cam.sensor_height_mm, cam.focal_mm)
    m = bl.margin_m
    lo, hi = geo.footprint_min - m, geo.footprint_max + m
    heading = bl.grid_angle_deg if bl.grid_angle_deg is not None else _auto_heading(
        geo.footprint_min, geo.footprint_max)
    if pattern == "lawnmower":
        return pat.lawnmower(lo, hi, geo.top_z, d, wh, pl.overlap_front, pl.overlap_side,
                             heading)
    if pattern == "double-grid":
        return pat.double_grid(lo, hi, geo.top_z, d, wh, pl.overlap_front, pl.overlap_side,
                               heading, bl.double_grid_tilt_deg)
    if pattern == "oblique":
        return pat.smart_oblique(lo, hi, geo.top_z, geo.ground_z, d, wh, pl.overlap_front,
                                 pl.overlap_side, heading, bl.oblique_tilt_deg)
    if pattern == "orbit":
        centre = 0.5 * (geo.footprint_min + geo.footprint_max)
        circum = 0.5 * float(np.linalg.norm(geo.footprint_max - geo.footprint_min))
        radii = list(bl.orbit_radii_m) or [circum + d]
        heights = list(bl.orbit_heights_m) or orbit_auto_heights(geo, cfg, wh[1])
        if bl.orbit_target_height_m is not None:
            targets = [bl.orbit_target_height_m] * len(heights)
        else:
            targets = [float(np.clip(z, geo.ground_z, geo.top_z)) for z in heights]
        return pat.orbit(centre, radii, heights, bl.orbit_angle_step_deg, targets)
    raise InputError(f"unknown pattern '{pattern}'", "--pattern", f"use one of {list(PATTERNS)}")


def orbit_auto_heights(geo: SceneGeometry, cfg: SkyplanConfig, image_h_m: float) -> list[float]:
    """Ring altitudes from the lowest allowed (and half a metre above the safety distance from
    the ground) up to the roof top, spaced so that the vertical image extent at the GSD
    distance overlaps by the side overlap."""
    step = image_h_m * (1 - cfg.planning.overlap_side)
    low = geo.ground_z + cfg.drone.safety_distance_m + 0.5  # clear of the ground
    z0 = max(cfg.drone.min_altitude_m, low, geo.ground_z + min(0.5 * step, 0.5 * geo.top_z))
    z1 = max(z0, geo.top_z)
    n = max(1, int(math.ceil((z1 - z0) / step - 1e-9)) + 1)
    return [float(z) for z in np.linspace(z0, z1, n)] if n > 1 else [float(z0)]


def filter_poses(poses: pat.PatternPoses, geo: SceneGeometry, cfg: SkyplanConfig
                 ) -> tuple[np.ndarray, dict[str, int]]:
    """Mask of poses that respect altitude limits, gimbal range and safety distance; the
    number dropped for each reason (a pose is counted under its first failing reason)."""
    dr = cfg.drone
    z = poses.positions[:, 2]
    bad_alt = (z < dr.min_altitude_m) | (z > dr.max_altitude_m)
    bad_gimbal = ~bad_alt & ((poses.pitches < dr.gimbal_pitch_min_deg - 1e-6)
                             | (poses.pitches > dr.gimbal_pitch_max_deg + 1e-6))
    clear = geo.clearance(poses.positions) if len(poses) else np.zeros(0)
    bad_safe = ~bad_alt & ~bad_gimbal & (clear < dr.safety_distance_m)
    keep = ~(bad_alt | bad_gimbal | bad_safe)
    return keep, {"altitude": int(bad_alt.sum()), "gimbal": int(bad_gimbal.sum()),
                  "safety": int(bad_safe.sum())}


def to_viewpoints(poses: pat.PatternPoses, keep: np.ndarray, geo: SceneGeometry,
                  cfg: SkyplanConfig, pattern: str, meta: dict) -> ViewpointSet:
    """Kept poses as viewpoints; target = first scene hit along the optical axis (else the
    designed aim point), GSD from that distance."""
    idx = np.flatnonzero(keep)
    pos = poses.positions[idx]
    dirs = direction_from_angles(poses.headings[idx], poses.pitches[idx]).reshape(-1, 3)
    t = geo.cast(pos, dirs) if len(idx) else np.zeros(0)
    aim_t = np.einsum("ij,ij->i", poses.aims[idx] - pos, dirs)
    t = np.where(np.isfinite(t), t, aim_t)
    targets = pos + t[:, None] * dirs
    heads = np.round(poses.headings[idx], 6) % 360.0
    vps = [Viewpoint(id=k, position=tuple(pos[k]), yaw_deg=float(heads[k]),
                     pitch_deg=float(poses.pitches[i]), target=tuple(targets[k]),
                     distance_m=float(t[k]), gsd_m=float(cfg.camera.gsd_at(float(t[k]))))
           for k, i in enumerate(idx)]
    return ViewpointSet(camera=cfg.camera, viewpoints=vps, source=pattern, meta=meta)


def baseline_pattern(ws: Workspace) -> str | None:
    """The pattern when the workspace's current ``viewpoints.json`` was written by `skyplan
    baseline` (its manifest records that file's digest), else None — so a chain runner can
    tell a baseline workspace from a planned one and not overwrite its viewpoints."""
    from skyplan.workspace import file_digest

    man = read_manifest(ws, "baseline")
    if not man or not ws.viewpoints.exists():
        return None
    if man.get("outputs", {}).get(ws.rel(ws.viewpoints)) != file_digest(ws.viewpoints):
        return None
    return man.get("pattern")


def run(ws: Workspace, cfg: SkyplanConfig, pattern: str | None = None) -> BaselineResult:
    """Generate a baseline pattern over the workspace's scene and write viewpoints.json/.csv.

    Without ``pattern``, the one recorded by the workspace's last `skyplan baseline` is reused
    (so a chain runner can rerun the step with ``run(ws, cfg)``).
    """
    started = time.time()
    if pattern is None:
        man = read_manifest(ws, "baseline")
        pattern = man.get("pattern") if man else None
        if pattern is None:
            raise InputError("no baseline pattern given or recorded", str(ws.root),
                             f"pass --pattern ({' | '.join(PATTERNS)})")
    if pattern not in PATTERNS:
        raise InputError(f"unknown pattern '{pattern}'", "--pattern",
                         f"use one of {list(PATTERNS)}")
    geo = load_geometry(ws, cfg)
    poses = generate(pattern, geo, cfg)
    keep, dropped = filter_poses(poses, geo, cfg)
    if not keep.any():
        raise InfeasibleError(
            f"every one of the {len(poses)} '{pattern}' poses violates a limit "
            f"(dropped: {dropped})", str(ws.root),
            "raise drone.max_altitude_m, lower drone.safety_distance_m or change the pattern")
    d = cfg.camera.distance_for_gsd(cfg.planning.gsd_m)
    kept_groups = Counter(g for g, k in zip(poses.groups, keep, strict=True) if k)
    meta = {
        "pattern": pattern,
        "geometry": geo.source,
        "geometry_inputs": [ws.rel(p) for p in geo.inputs],
        "footprint_min": [round(float(x), 4) for x in geo.footprint_min],
        "footprint_max": [round(float(x), 4) for x in geo.footprint_max],
        "roof_top_z": round(geo.top_z, 4),
        "margin_m": cfg.baseline.margin_m,
        "target_gsd_m": cfg.planning.gsd_m,
        "gsd_distance_m": round(d, 4),
        "overlap_front": cfg.planning.overlap_front,
        "overlap_side": cfg.planning.overlap_side,
        "params": {k: (round(v, 4) if isinstance(v, float) else v)
                   for k, v in poses.params.items()},
        "n_generated": len(poses),
        "dropped": dropped,
        "routes": dict(sorted(kept_groups.items())),
    }
    if geo.source == "voxels":
        glo, ghi = np.asarray(geo.notes["grid_min"]), np.asarray(geo.notes["grid_max"])
        kp = poses.positions[keep]
        meta["outside_map"] = int(np.any((kp < glo) | (kp > ghi), axis=1).sum())
        meta["stray_voxels_ignored"] = geo.notes["stray_voxels_ignored"]
    vs = to_viewpoints(poses, keep, geo, cfg, pattern, meta)
    ws.save_viewpoints(vs)
    record(ws, "baseline", cfg, started, inputs=geo.inputs,
           extra={"pattern": pattern, "n_viewpoints": len(vs.viewpoints),
                             "dropped": dropped})
    return BaselineResult(pattern=pattern, n_viewpoints=len(vs.viewpoints),
                          n_generated=len(poses), dropped=dropped, geometry=geo.source,
                          distance_m=d, path=ws.viewpoints)
