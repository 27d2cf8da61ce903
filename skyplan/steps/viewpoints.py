"""`skyplan viewpoints`: best-coverage viewpoints from the fused voxel map (paper §3.2).

Stages (timed separately; the wall times go to the step's manifest, never into
``viewpoints.json``, so identical plans are byte-identical files):

1. **sampling** — stand-off d from the target GSD (clamped to [safety, max range]), sample
   spacing from the footprint at d and the overlaps, an even Poisson-disk subset of the
   fused surface cloud at that spacing;
2. **direction** — shooting direction per sample: the paper's tangent circle
   (:mod:`skyplan.geometry.tangent`) or the TSDF-gradient normal;
3. **feasibility** — camera at P − d·direction; poses in unknown/occupied space, closer than
   the safety distance, outside the altitude or gimbal limits, or with an occluded line of
   sight are repaired (other distances within the GSD limit, directions rotated within
   cones, the camera axis clamped into the gimbal range with the target off-axis, upward
   rays shortened to the altitude floor) or, failing that, counted as uncovered; around
   samples with no or only a close pose the targets are resampled densely; a few tilted
   extra candidates per sample (cone and about the normal) widen the pool;
4. **selection** — coverage pairs (frustum, unoccluded, incidence, GSD), then the smallest
   greedy set with ≥ k views per coverable sample and a minimum parallax.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InfeasibleError, InputError
from skyplan.formats.meshes import native_quiet
from skyplan.formats.viewpoints import Viewpoint, ViewpointSet
from skyplan.formats.voxels import FREE, VoxelMap
from skyplan.geometry.angles import angles_from_direction, direction_from_angles
from skyplan.geometry.change import (
    changed_mask,
    dilate,
    points_in,
    points_in_or_out,
    unsettled,
    voxels_of,
)
from skyplan.geometry.ground import ground_mask
from skyplan.geometry.multicover import greedy_multicover
from skyplan.geometry.sampling import even_extend, even_subsample
from skyplan.geometry.selection import reconstruct_greedy
from skyplan.geometry.tangent import CASES, shared_slabs, tangent_directions
from skyplan.geometry.target import in_target
from skyplan.geometry.viewgraph import GraphBuilder, LinkRule, drop_covered, induced
from skyplan.geometry.viewgraph import bridge as bridge_views
from skyplan.geometry.visibility import (
    any_seen,
    camera_rotations,
    line_of_sight,
    observations,
    pair_ranges,
    probe_poses,
    raycasting_scene,
)
from skyplan.manifest import files_match, read_manifest, settings_match
from skyplan.pipeline import TABLE, record
from skyplan.ui import info, track
from skyplan.workspace import Workspace, file_digest

EPS_DEG = 1e-6
#: angle slack when a written pose is checked again (positions and normals are rounded to
#: 1e-6, angles to 1e-4 deg in viewpoints.json: a pose at a limit must not fail by rounding)
ROUNDING_DEG = 2e-3


@dataclass
class ViewpointsResult:
    viewpoints: ViewpointSet
    stats: dict[str, Any] = field(default_factory=dict)
    #: the view graph's surface points and normals the plan used (saved for a replan)
    graph: tuple[np.ndarray, np.ndarray] | None = None


# --- inputs --------------------------------------------------------------------------------
def check_fuse_outputs(ws: Workspace) -> None:
    """Missing or stale ``WS/voxels/`` (fuse manifest disagrees with the files) -> InputError."""
    for p in (ws.surface, ws.voxel_mesh, ws.occupancy):
        if not p.exists():
            raise InputError("missing voxel map file", str(p), "run `skyplan fuse` first")
    man = read_manifest(ws, "fuse")
    if man is None:
        raise InputError("no fuse manifest: the voxel map is of unknown origin",
                         str(ws.manifest_path("fuse")), "rerun `skyplan fuse`")
    outs = man.get("outputs", {})
    whole = ws.rel(ws.voxels_dir)
    if whole in outs:                          # a manifest that records the folder as one
        if outs[whole] != file_digest(ws.voxels_dir):
            raise InputError("stale voxel map: WS/voxels differs from what `skyplan fuse` "
                             "wrote", str(ws.voxels_dir), "rerun `skyplan fuse`")
        return
    for p in (ws.surface, ws.voxel_mesh, ws.occupancy):
        rel = ws.rel(p)
        if rel not in outs or outs[rel] != file_digest(p):
            raise InputError("stale voxel map: the file differs from what `skyplan fuse` wrote",
                             str(p), "rerun `skyplan fuse`")


def read_surface(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit normals of ``surface.ply``."""
    import open3d as o3d

    if not ws.surface.is_file():
        raise InputError("missing fused surface", str(ws.surface), "run `skyplan fuse` first")
    with native_quiet():
        pcd = o3d.io.read_point_cloud(str(ws.surface))
    pts = np.asarray(pcd.points, dtype=float)
    if len(pts) == 0:
        raise InputError("empty fused surface (no points)", str(ws.surface),
                         "scan the scene (it saw no surface) and rerun `skyplan fuse`")
    if not pcd.has_normals():
        raise InputError("fused surface has no normals", str(ws.surface), "rerun `skyplan fuse`")
    nrm = np.asarray(pcd.normals, dtype=float)
    length = np.linalg.norm(nrm, axis=1)
    ok = np.all(np.isfinite(pts), axis=1) & np.isfinite(length) & (length > 0.5)
    if not ok.any():
        raise InputError("fused surface has no usable point (non-finite or zero normals)",
                         str(ws.surface), "rerun `skyplan fuse`")
    return pts[ok], nrm[ok] / length[ok, None]


def read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    with native_quiet():
        m = o3d.io.read_triangle_mesh(str(path))
    return np.asarray(m.vertices, float), np.asarray(m.triangles, np.int64)


# --- stand-off and spacing -----------------------------------------------------------------
def standoff(cfg: SkyplanConfig) -> dict[str, float]:
    """d from the GSD clamped to [safety, max range]; spacing from footprint and overlaps."""
    cam, pl, dr, vc = cfg.camera, cfg.planning, cfg.drone, cfg.viewpoints
    d_gsd = cam.distance_for_gsd(pl.gsd_m)
    d_lim = pl.gsd_max_factor * d_gsd                         # farthest range meeting the GSD
    if vc.max_distance_m < dr.safety_distance_m:
        raise InfeasibleError(
            f"max stand-off {vc.max_distance_m} m is below the safety distance "
            f"{dr.safety_distance_m} m", "viewpoints.max_distance_m", "raise it")
    d = min(max(d_gsd, dr.safety_distance_m), vc.max_distance_m)
    if d > d_lim + 1e-9:
        raise InfeasibleError(
            f"target GSD {pl.gsd_m * 1000:.3g} mm needs a stand-off of {d_gsd:.2f} m "
            f"(at most {d_lim:.2f} m within gsd_max_factor), but the safety distance is "
            f"{dr.safety_distance_m} m", "planning.gsd_m",
            "raise planning.gsd_m or gsd_max_factor, lower drone.safety_distance_m, "
            "or use a longer lens")
    fw, fh = cam.footprint_m(d)
    spacing = min(fw * (1 - pl.overlap_side), fh * (1 - pl.overlap_front))
    return {"d_gsd_m": d_gsd, "distance_m": d, "gsd_m": cam.gsd_at(d), "range_limit_m": d_lim,
            "footprint_w_m": fw, "footprint_h_m": fh, "spacing_m": spacing}


# --- directions ----------------------------------------------------------------------------
def _basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.where((np.abs(u[:, 2]) < 0.9)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    e1 = np.cross(ref, u)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(u, e1)


def rotate_in_cone(u: np.ndarray, beta_deg: float, phi: np.ndarray | float,
                   basis: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Directions tilted by ``beta_deg`` from ``u`` (M, 3) towards azimuth ``phi`` (rad);
    ``basis``: ``_basis(u)`` when already known."""
    e1, e2 = basis or _basis(u)
    b = math.radians(beta_deg)
    phi = np.broadcast_to(np.asarray(phi, float), (len(u),))
    return math.cos(b) * u + math.sin(b) * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def rotate_about(u: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    """Rodrigues rotation of each ``u`` (M, 3) by ``deg`` about the unit ``axis`` (M, 3)."""
    t = math.radians(deg)
    k = axis
    return (u * math.cos(t) + np.cross(k, u) * math.sin(t)
            + k * np.einsum("nc,nc->n", k, u)[:, None] * (1 - math.cos(t)))


def clamp_pitch(u: np.ndarray, lo: float, hi: float) -> np.ndarray:
    h, p = angles_from_direction(u)
    return direction_from_angles(h, np.clip(p, lo, hi))


def inside_along(scene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """True where the first hit along each ray is a back face (the origin is inside a solid)."""
    import open3d as o3d

    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    res = scene.cast_rays(o3d.core.Tensor(rays))
    hit = np.isfinite(res["t_hit"].numpy())
    n = res["primitive_normals"].numpy()
    return hit & (np.einsum("nc,nc->n", n, dirs) > 0)


def centroid_radius(cfg: SkyplanConfig) -> float:
    """Radius of the section centroid A: ``centroid_radius_m``; 0 = whole slab, except for
    ``selection: paper``, where A comes from the local structure (default: the stand-off)."""
    vc = cfg.viewpoints
    if vc.centroid_radius_m > 0 or vc.selection != "paper":
        return vc.centroid_radius_m
    return standoff(cfg)["distance_m"]


def shooting_directions(dense: np.ndarray, dense_n: np.ndarray, idx: np.ndarray,
                        cfg: SkyplanConfig, scene, vm: VoxelMap
                        ) -> tuple[np.ndarray, dict[str, Any]]:
    """Unit shooting directions (camera -> surface) of the samples ``dense[idx]``."""
    vc = cfg.viewpoints
    P = dense[idx]
    stats: dict[str, Any] = {"method": cfg.planning.method}
    if cfg.planning.method == "normal":
        return -dense_n[idx], stats
    half = 0.5 * (vc.section_thickness_m or 2.0 * cfg.planning.voxel_size_m)
    res = tangent_directions(dense, P, vc.neighbor_radius_m, half, vc.section_points,
                             vc.line_fit_neighbors, vc.min_section_points, vc.parallel_deg,
                             vc.straight_radius_factor, dense_normals=dense_n,
                             sample_normals=dense_n[idx], progress=track,
                             centroid_radius=centroid_radius(cfg))
    u = res["direction"]
    stats["yaw_cases"] = {CASES[k]: int((res["yaw_case"] == k).sum()) for k in CASES}
    stats["pitch_cases"] = {CASES[k]: int((res["pitch_case"] == k).sum()) for k in CASES}
    undefined = np.linalg.norm(u, axis=1) < 0.5
    u[undefined] = -dense_n[idx][undefined]
    stats["fallback_normal"] = int(undefined.sum())
    # Side check (deviation, see docs): a ray from P towards the camera must not hit a back
    # face of the fused mesh first (the camera side would be inside the solid); the occupancy
    # grid backs it up 1.5 voxels away (meshes with coincident faces). Always applied where
    # the centroid test had no answer (centroid on the line).
    eps = 0.1 * cfg.planning.voxel_size_m
    delta = 1.5 * vm.voxel_size
    cam_in = vm.state_at(P - delta * u) != FREE           # camera side not known free
    far_in = vm.state_at(P + delta * u) != FREE
    if scene is not None:
        ray_cam = inside_along(scene, P - eps * u, -u)
        ray_far = inside_along(scene, P + eps * u, u)
        decided = ray_cam | ray_far
        cam_in = np.where(decided, ray_cam, cam_in)
        far_in = np.where(decided, ray_far, far_in)
    flip = cam_in & ~far_in
    amb = (res["pitch_case"] == 3) | (res["yaw_case"] == 3)
    if not vc.tangent_side_check or vc.selection == "paper":
        flip &= amb
    u[flip] = -u[flip]
    stats["side_flips"] = int(flip.sum())
    return u, stats


# --- feasibility ---------------------------------------------------------------------------
def in_frame(axes: np.ndarray, rays: np.ndarray, cfg: SkyplanConfig) -> np.ndarray:
    """True where the ray towards a view's target projects inside ``aim_frame_frac`` of the
    half image of a camera looking along ``axes`` (always true for ``rays == axes``)."""
    h, p = angles_from_direction(axes)
    R = camera_rotations(h, p)
    cam = cfg.camera
    x, y, z = (np.einsum("nc,nc->n", rays, R[:, :, i]) for i in range(3))
    m = cfg.viewpoints.aim_frame_frac
    zz = np.maximum(z, 1e-12)
    return ((z > 1e-6) & (np.abs(cam.fx_px * x / zz) <= m * 0.5 * cam.width_px + 1e-9)
            & (np.abs(cam.fy_px * y / zz) <= m * 0.5 * cam.height_px + 1e-9))


def feasible(cams: np.ndarray, targets: np.ndarray, dirs: np.ndarray, vm: VoxelMap, scene,
             cfg: SkyplanConfig, tol: float, normals: np.ndarray | None = None,
             clearance_out: np.ndarray | None = None,
             rays: np.ndarray | None = None, slack_deg: float = 0.0) -> np.ndarray:
    """Pose checks: altitude, gimbal (on the camera axis ``dirs``), own target in frame and
    below the incidence limit (on the ray ``rays`` camera -> target, default the axis), free
    known space, safety clearance, line of sight. ``clearance_out`` receives the clearance
    where computed; ``slack_deg`` widens the angle limits (the rounding of a written pose)."""
    dr = cfg.drone
    rays = dirs if rays is None else rays
    _, pitch = angles_from_direction(dirs)
    eps = EPS_DEG + slack_deg
    ok = ((cams[:, 2] >= dr.min_altitude_m) & (cams[:, 2] <= dr.max_altitude_m)
          & (pitch >= dr.gimbal_pitch_min_deg - eps) & (pitch <= dr.gimbal_pitch_max_deg + eps))
    if rays is not dirs:
        ok &= in_frame(dirs, rays, cfg)
    if normals is not None:
        cos_max = math.cos(math.radians(cfg.planning.incidence_max_deg + slack_deg)) - 1e-9
        ok &= -np.einsum("nc,nc->n", rays, normals) >= cos_max
    i = np.flatnonzero(ok)
    # at the position as viewpoints.json stores it (6 decimals), which route checks: a pose
    # on the safety boundary (clearance exactly 3 voxels) must not round to 1e-7 m inside it
    at = np.round(cams[i], 6)
    clr = vm.clearance(at)
    if clearance_out is not None:
        clearance_out[i] = clr
    ok[i] = (vm.state_at(at) == FREE) & (clr >= dr.safety_distance_m)
    i = np.flatnonzero(ok)
    ok[i] = line_of_sight(scene, cams[i], targets[i], tol)
    return ok


def aim(w: np.ndarray, P: np.ndarray, r: np.ndarray | float, cfg: SkyplanConfig,
        vm: VoxelMap) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and axis for shooting ray ``w`` (camera -> P) at range ``r``.

    With ``viewpoints.offaxis_aim`` the camera stays on the ray and only its *axis* is
    clamped into the gimbal range (the target then lies off the image centre, checked by
    :func:`in_frame`); otherwise the ray itself is clamped (the target on the axis). With
    ``viewpoints.altitude_clamp`` an upward ray is shortened so the camera stays one voxel
    above the altitude floor instead of dropping below it (undersides: eaves, overhangs).
    """
    dr, vc = cfg.drone, cfg.viewpoints
    axis = clamp_pitch(w, dr.gimbal_pitch_min_deg, dr.gimbal_pitch_max_deg)
    ray = w if vc.offaxis_aim else axis
    r = np.broadcast_to(np.asarray(r, float), (len(w),)).copy()
    if vc.altitude_clamp:
        up = ray[:, 2] > 1e-6
        floor = dr.min_altitude_m + 0.5 * vm.voxel_size
        r_alt = (P[up, 2] - floor) / ray[up, 2]
        r[up] = np.minimum(r[up], np.maximum(r_alt, 0.0))
    return P - r[:, None] * ray, axis


def repair_groups(cfg: SkyplanConfig, geo: dict[str, float]) -> list[tuple[float, float]]:
    """(cone deg, distance factor) in order of preference; each group tries all azimuths."""
    vc, dr = cfg.viewpoints, cfg.drone
    facs = [f for f in vc.repair_distance_factors
            if dr.safety_distance_m <= f * geo["distance_m"] <= geo["range_limit_m"] + 1e-9]
    facs = sorted(set(facs), key=lambda f: abs(math.log(f)))
    if vc.selection == "paper":                  # the paper's pose or none (no repair)
        return []
    return [(beta, f) for beta in [0.0, *vc.repair_cone_deg] for f in facs]


def place_poses(P: np.ndarray, Pn: np.ndarray, u: np.ndarray, cfg: SkyplanConfig,
                geo: dict[str, float], vm: VoxelMap, scene, tol: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """Feasible base pose per sample (repairing where needed): cams, rays, axes, ok, counts.

    Repairs go through (cone angle, distance factor) groups in order of preference; in a
    group every azimuth is tried (placed by :func:`aim`) and the feasible pose with the
    largest clearance wins. ``rays`` point from the camera to its target, ``axes`` are the
    camera's optical axes (equal unless the target is aimed at off-axis).
    """
    vc = cfg.viewpoints
    d = geo["distance_m"]
    cams = P - d * u
    dirs = u.copy()
    rays = u.copy()
    ok = feasible(cams, P, u, vm, scene, cfg, tol, Pn)
    n_primary = int(ok.sum())
    todo = np.flatnonzero(~ok)
    n_off = 0
    for beta, f in track(repair_groups(cfg, geo), "repairing poses"):
        if len(todo) == 0:
            break
        n_az = 1 if beta == 0 else vc.repair_azimuths
        cs, ws, axs = [], [], []
        ut = u[todo]
        basis = _basis(ut) if beta > 0 else None          # shared by the group's azimuths
        for a in range(n_az):
            w = rotate_in_cone(ut, beta, 2 * math.pi * a / n_az, basis) if beta > 0 else ut
            c, ax = aim(w, P[todo], f * d, cfg, vm)
            cs.append(c)
            ws.append(w if vc.offaxis_aim else ax)
            axs.append(ax)
        # every azimuth checked in one call; per sample the first with the largest clearance
        c, ray, ax = (np.concatenate(x) for x in (cs, ws, axs))
        clr = np.full(len(c), -np.inf)
        good = feasible(c, np.tile(P[todo], (n_az, 1)), ax, vm, scene, cfg, tol,
                        np.tile(Pn[todo], (n_az, 1)), clr, ray)
        clr = np.where(good, clr, -np.inf).reshape(n_az, len(todo))
        pick = np.argmax(clr, axis=0)
        found = np.isfinite(clr[pick, np.arange(len(todo))])
        at = (pick * len(todo) + np.arange(len(todo)))[found]
        hit = todo[found]
        bw, ba = ray[at], ax[at]
        cams[hit], rays[hit], dirs[hit], ok[hit] = c[at], bw, ba, True
        n_off += int((np.einsum("nc,nc->n", bw, ba) < 1 - 1e-9).sum())
        todo = todo[~found]
    return cams, rays, dirs, ok, {"primary_feasible": n_primary,
                                  "repaired": int(ok.sum()) - n_primary,
                                  "repaired_offaxis": n_off,
                                  "no_feasible_pose": int((~ok).sum())}


def densify_targets(dense: np.ndarray, dense_n: np.ndarray, idx: np.ndarray, cams: np.ndarray,
                    ok: np.ndarray, cfg: SkyplanConfig, geo: dict[str, float],
                    within: np.ndarray | None = None) -> np.ndarray:
    """Extra view targets (dense indices) where the stand-off spacing is too coarse.

    The sample spacing comes from the footprint at the stand-off d. Where a sample has no
    feasible pose, or only one much closer than d (undersides: the camera is pulled in
    under the eave to keep above the altitude floor), its footprint is far smaller and one
    target per spacing² leaves gaps, or misses the narrow coverable strip altogether. The
    sample's territory (dense points whose nearest same-side sample it is) is then sampled
    again at ``densify_factor`` x spacing. ``within``: only these dense points (a replan's
    region) form territories.
    """
    from scipy.spatial import cKDTree

    f = cfg.viewpoints.densify_factor
    if f >= 1 or len(idx) == 0:
        return np.zeros(0, np.int64)
    P = dense[idx]
    rng_ = np.linalg.norm(P - cams, axis=1)
    flag = ~ok | (rng_ < f * geo["distance_m"])
    if not flag.any():
        return np.zeros(0, np.int64)
    k = min(4, len(idx))
    pts = np.arange(len(dense)) if within is None else within
    D, Dn = _part(dense, within), _part(dense_n, within)
    _, nn = cKDTree(P).query(D, k=k)
    nn = nn.reshape(len(D), k)
    same = np.einsum("nkc,nc->nk", dense_n[idx][nn], Dn) > 0.5
    first = np.where(same.any(axis=1), nn[np.arange(len(D)), same.argmax(axis=1)], -1)
    terr = pts[np.flatnonzero((first >= 0) & flag[np.maximum(first, 0)])]
    if len(terr) == 0:
        return np.zeros(0, np.int64)
    sub = even_subsample(dense[terr], f * geo["spacing_m"], seed=cfg.seed + 2,
                         normals=dense_n[terr])
    return np.setdiff1d(terr[sub], idx)


# --- reachability --------------------------------------------------------------------------
def reachability(fs, sources: np.ndarray):
    """The test cameras -> connected to every airport (no usable airport: nothing to connect
    to, every camera passes; route refuses such a fleet anyway)."""
    def reachable(c: np.ndarray) -> np.ndarray:
        return fs.reachable(sources, c) if len(sources) else np.ones(len(c), bool)

    return reachable


def airport_space(vm: VoxelMap, cfg: SkyplanConfig, reuse=None):
    """Route's safe-space roadmap (reusing the edge tests ``reuse`` of an earlier map), the
    take-off column tops of the fleet's usable airports, and the refusal lines of the others
    (`route` refuses those airports itself)."""
    from skyplan.geometry.flight import resolve_fleet
    from skyplan.geometry.safety import check_airport, make_freespace

    fs = make_freespace(vm, cfg, reuse)
    tops, bad = [], []
    for s in resolve_fleet(cfg):
        try:
            tops.append(s.airport + [0.0, 0.0, check_airport(s, vm, cfg, fs)])
        except InputError as err:
            bad.append(err.what)
    tops = np.unique(np.array(tops, float).reshape(-1, 3), axis=0)
    return fs, tops, sorted(set(bad))


# --- the step ------------------------------------------------------------------------------
@dataclass
class Fixed:
    """Views chosen before the selection (an incremental replan's kept views): they join
    the pool first and stay selected; the plan's result holds only the views it adds."""

    cams: np.ndarray
    axes: np.ndarray
    targets: np.ndarray
    normals: np.ndarray

    def __len__(self) -> int:
        return len(self.cams)


def _part(a: np.ndarray, within: np.ndarray | None) -> np.ndarray:
    return a if within is None else a[within]


def planning_config(cfg: SkyplanConfig) -> SkyplanConfig:
    """``cfg`` with the planner's incidence limit: ``planning.incidence_max_deg`` less
    ``viewpoints.incidence_margin_deg`` (the margin then 0, so applying it twice is a no-op)."""
    m = cfg.viewpoints.incidence_margin_deg
    if m <= 0:
        return cfg
    lim = cfg.planning.incidence_max_deg - m
    if lim < 10.0:
        raise InputError("viewpoints.incidence_margin_deg leaves an incidence limit under 10°",
                         f"{cfg.planning.incidence_max_deg} - {m}",
                         "lower viewpoints.incidence_margin_deg")
    return cfg.model_copy(update={
        "planning": cfg.planning.model_copy(update={"incidence_max_deg": lim}),
        "viewpoints": cfg.viewpoints.model_copy(update={"incidence_margin_deg": 0.0})})


def plan(dense: np.ndarray, dense_n: np.ndarray, vm: VoxelMap,
         mesh: tuple[np.ndarray, np.ndarray], cfg: SkyplanConfig,
         region: np.ndarray | None = None, fixed: Fixed | None = None, first_id: int = 0,
         space=None, link_incidence_deg: float | None = None,
         graph: tuple[np.ndarray, np.ndarray] | None = None) -> ViewpointsResult:
    """Plan viewpoints from in-memory inputs (used by the step and the benchmark):
    ``region`` (indices of ``dense``): targets and cover points only there (a replan);
    ``fixed``: views already chosen, which the selection builds on; new ids from
    ``first_id``; ``space``: :func:`airport_space` of ``vm`` when already built; ``graph``:
    the view graph's points (:func:`graph_points`). Plans at :func:`planning_config`'s
    incidence; the graph links at ``link_incidence_deg`` (default: ``cfg``'s)."""
    inc_full, cfg = link_incidence_deg or cfg.planning.incidence_max_deg, planning_config(cfg)
    vc, pl = cfg.viewpoints, cfg.planning
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    geo = standoff(cfg)
    region, idx, ground = view_targets(dense, dense_n, cfg, geo, region)
    n_base = len(idx)
    timings["sampling"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    scene = raycasting_scene(*mesh) if len(mesh[1]) else None
    with shared_slabs(dense):          # the densified targets' directions reuse the slabs
        u, dstats = shooting_directions(dense, dense_n, idx, cfg, scene, vm)
        timings["direction"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        tol = vc.occlusion_tol_m or 0.5 * pl.voxel_size_m
        idx, idx2, cams, rays, dirs, ok, fstats = base_poses(dense, dense_n, idx, u, cfg, geo,
                                                             vm, scene, tol, region)
    P, Pn = dense[idx], dense_n[idx]
    pool_c, pool_d, pool_s, n_base_pool = candidate_pool(P, Pn, cams, rays, dirs, ok, cfg, vm,
                                                         scene, tol)
    timings["feasibility"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pool_c, pool_d, pool_s, reachable = reachable_pool(pool_c, pool_d, pool_s, n_base_pool, vm,
                                                       cfg, fstats, space)
    timings["reachability"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    Q, Qn = cover_points(dense, dense_n, idx, idx2, cfg, geo, region)
    pool_t, pool_n = P[pool_s], Pn[pool_s]
    n_fix = 0 if fixed is None else len(fixed)
    pool_c, pool_d, pool_t, pool_n = _fixed_first(fixed, pool_c, pool_d, pool_t, pool_n)
    heading, pitch = angles_from_direction(pool_d)
    obs = observations(pool_c, heading, pitch, cfg.camera, Q, Qn, geo["range_limit_m"],
                       pl.incidence_max_deg, scene, tol,
                       geometry=vc.selection == "multicover")
    cap = np.bincount(obs.sample, minlength=len(Q))
    hard = np.where(cap < pl.min_views, vc.probe_margin_views, 0)   # undersides and the like
    if vc.probe_views > 0 and vc.selection not in ("none", "paper"):
        pool_c, pool_d, pool_t, pool_n, heading, pitch, obs, cap, n_probe = probe_candidates(
            Q, Qn, cap, obs, pool_c, pool_d, pool_t, pool_n, heading, pitch, cfg, geo, vm,
            scene, tol, reachable)
        fstats["probe_candidates"] = n_probe
    ctx = _graph_context(dense, dense_n, mesh, cfg, geo, graph, timings,
                         (vm, scene, tol, reachable, geo, inc_full))
    pool = pool_c, pool_d, pool_t, pool_n, heading, pitch
    pool, obs, cap, gobs = linkable_pool(pool, obs, cap, ctx, cfg, n_fix, fstats)
    pool_c, pool_d, pool_t, pool_n, heading, pitch = pool
    sel, sstats, h_pred = select_views(obs, pool_c, Q, Qn, cap, cfg, geo, n_fix, hard)
    timings["selection"] = time.perf_counter() - t0 - timings["graph_points"]

    t0 = time.perf_counter()
    area = cover_area(mesh, len(P), geo) * (1.0 if region is None
                                            else len(region) / max(len(dense), 1))
    sel, br, gstats = connect_views(sel, pool_c, pool_d, cfg, ctx, gobs, obs, n_fix)
    pool = with_bridges((pool_c, pool_t, pool_n, heading, pitch), br)
    kept = sel[sel >= n_fix]
    gstats["bridge_ids"] = (first_id + np.searchsorted(kept, gstats.pop("_added", []))).tolist()
    timings["view_graph"] = time.perf_counter() - t0

    counts = {"dense_points": int(len(dense)), **ground, "samples": int(n_base), **dstats,
              **fstats,
              **gstats, "pool": int(len(pool[0])), "selected": int(len(sel)),
              **sstats, "cover_points": int(len(Q)),
              "observation_pairs": int(len(obs.view)), "selection": vc.selection,
              **coverage_stats(obs, sel, pool, cap, area, cfg, geo)}
    return _result(cfg, geo, kept, first_id, pool, counts, h_pred, timings, (ctx.Q, ctx.Qn))


def target_region(dense: np.ndarray, dense_n: np.ndarray, cfg: SkyplanConfig,
                  region: np.ndarray | None = None) -> tuple[np.ndarray | None, dict[str, int]]:
    """The dense points the plan targets and covers: ``region`` (None: all) within
    ``viewpoints.target_bounds_xy`` (a block's footprint), less the ground with
    ``viewpoints.targets: structure`` (:func:`skyplan.geometry.ground.ground_mask`, on the map
    itself); and ``{"ground_points": n}`` then (else ``{}``)."""
    vc = cfg.viewpoints
    inside = in_target(dense, cfg)
    if inside is not None:
        region = np.flatnonzero(inside) if region is None else region[inside[region]]
    if vc.targets == "all":
        return region, {}
    g = ground_mask(dense, dense_n, vc.ground_cell_m, vc.ground_step_m, vc.ground_height_m)
    return (np.flatnonzero(~g) if region is None else region[~g[region]],
            {"ground_points": int(g.sum())})


def view_targets(dense: np.ndarray, dense_n: np.ndarray, cfg: SkyplanConfig,
                 geo: dict[str, float], region: np.ndarray | None = None):
    """The plan's region (:func:`target_region`), its view targets (an even subset at the
    spacing; indices into ``dense``) and the ground count."""
    region, ground = target_region(dense, dense_n, cfg, region)
    if ground and not len(region):
        raise InfeasibleError("viewpoints.targets is structure, but the map holds only ground",
                              f"{len(dense)} fused points, {ground['ground_points']} ground",
                              "set viewpoints.targets: all, or lower viewpoints.ground_step_m")
    idx = even_subsample(_part(dense, region), geo["spacing_m"], seed=cfg.seed,
                         normals=_part(dense_n, region))
    return region, (idx if region is None else region[idx]), ground


def _graph_context(dense: np.ndarray, dense_n: np.ndarray, mesh, cfg: SkyplanConfig,
                   geo: dict[str, float], graph, timings: dict[str, float], rest: tuple
                   ) -> GraphContext:
    """The plan's :class:`GraphContext` on :func:`graph_points` (``rest``: its fields after
    the points); the time taken goes to ``timings["graph_points"]``."""
    t0 = time.perf_counter()
    ctx = GraphContext(*graph_points(dense, dense_n, mesh, cfg, geo, graph), *rest)
    timings["graph_points"] = time.perf_counter() - t0
    return ctx


def _fixed_first(fixed: Fixed | None, *pool: np.ndarray) -> tuple[np.ndarray, ...]:
    """The pool's cams, axes, targets and normals with the fixed views first."""
    if fixed is None or not len(fixed):
        return pool
    return tuple(np.concatenate([f, x]) for f, x in zip(
        (fixed.cams, fixed.axes, fixed.targets, fixed.normals), pool, strict=True))


def _result(cfg: SkyplanConfig, geo: dict[str, float], sel: np.ndarray, first_id: int, pool,
            counts: dict[str, Any], h_pred: np.ndarray | None,
            timings: dict[str, float], graph=None) -> ViewpointsResult:
    """The selected pool views as viewpoints (ids from ``first_id``) with the plan's stats
    (and its view-graph points ``graph``)."""
    pool_c, pool_t, pool_n, heading, pitch = pool
    dist = np.linalg.norm(pool_t[sel] - pool_c[sel], axis=1)
    vps = [Viewpoint(id=first_id + k, position=tuple(pool_c[j]), yaw_deg=float(heading[j]),
                     pitch_deg=float(pitch[j]), target=tuple(pool_t[j]),
                     distance_m=float(dist[k]), gsd_m=cfg.camera.gsd_at(float(dist[k])),
                     normal=tuple(pool_n[j])) for k, j in enumerate(sel)]
    vc = cfg.viewpoints
    stats = {
        **{k_: round(v, 6) for k_, v in geo.items()}, **counts,
        **({} if h_pred is None else {
            "predicted_h_mean": round(float(h_pred.mean()), 4),
            "predicted_h_ge_3_frac": round(float((h_pred >= 3.0).mean()), 4),
            "predicted_h_ge_target_frac": round(float((h_pred >= vc.h_target).mean()), 4)}),
        "timings_s": {k_: round(v, 4) for k_, v in timings.items()},
    }
    meta = {k_: v for k_, v in stats.items() if k_ != "timings_s"}
    vs = ViewpointSet(camera=cfg.camera, viewpoints=vps, source="skyplan", meta=meta)
    return ViewpointsResult(viewpoints=vs, stats=stats, graph=graph)


def base_poses(dense: np.ndarray, dense_n: np.ndarray, idx: np.ndarray, u: np.ndarray,
               cfg: SkyplanConfig, geo: dict[str, float], vm: VoxelMap, scene, tol: float,
               within: np.ndarray | None = None):
    """Base pose per sample (:func:`place_poses`), then per densified target
    (:func:`densify_targets`): ``idx`` extended by the densified ``idx2``, and per target
    cams, rays, axes, ok, with the feasibility counts."""
    cams, rays, dirs, ok, fstats = place_poses(dense[idx], dense_n[idx], u, cfg, geo, vm, scene,
                                               tol)
    idx2 = (np.zeros(0, np.int64) if cfg.viewpoints.selection == "paper"
            else densify_targets(dense, dense_n, idx, cams, ok, cfg, geo, within))
    fstats["densified_targets"] = int(len(idx2))
    if len(idx2):
        u2, _ = shooting_directions(dense, dense_n, idx2, cfg, scene, vm)
        c2, r2, a2, ok2, _ = place_poses(dense[idx2], dense_n[idx2], u2, cfg, geo, vm, scene,
                                         tol)
        fstats["densified_feasible"] = int(ok2.sum())
        idx = np.concatenate([idx, idx2])
        cams, rays, dirs = (np.concatenate(x) for x in ((cams, c2), (rays, r2), (dirs, a2)))
        ok = np.concatenate([ok, ok2])
    return idx, idx2, cams, rays, dirs, ok, fstats


def candidate_pool(P: np.ndarray, Pn: np.ndarray, cams: np.ndarray, rays: np.ndarray,
                   dirs: np.ndarray, ok: np.ndarray, cfg: SkyplanConfig, vm: VoxelMap, scene,
                   tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Candidate cameras, axes and target index: the feasible base poses (first, their count
    returned) plus tilted extras (rays tilted in a cone or about the normal, axes re-aimed)
    and, for ``selection: reconstruct``, the base rays at closer or farther ranges (farther
    ones within the GSD range limit)."""
    vc = cfg.viewpoints
    base = np.flatnonzero(ok)
    pool_c, pool_d, pool_s = [cams[base]], [dirs[base]], [base]
    dist = np.linalg.norm(P[base] - cams[base], axis=1)

    def add(w: np.ndarray, r: np.ndarray, keep: np.ndarray | bool = True) -> None:
        c, ax = aim(w, P[base], r, cfg, vm)
        ray = w if vc.offaxis_aim else ax
        good = feasible(c, P[base], ax, vm, scene, cfg, tol, Pn[base], None, ray) & keep
        pool_c.append(c[good])
        pool_d.append(ax[good])
        pool_s.append(base[good])

    if vc.pool_cone_views and vc.pool_cone_deg > 0 and len(base) and vc.selection != "paper":
        rng = np.random.default_rng(cfg.seed)
        off = rng.random(len(base)) * 2 * np.pi
        rb = rays[base]
        basis = _basis(rb)
        for a in range(vc.pool_cone_views):
            add(rotate_in_cone(rb, vc.pool_cone_deg, off + 2 * np.pi * a / vc.pool_cone_views,
                               basis), dist)
        # the base ray swung about the surface normal: same incidence, other azimuth (the
        # only useful extras of a pose at the incidence limit, e.g. under an eave)
        for sgn in (1.0, -1.0)[:vc.pool_normal_views]:
            add(rotate_about(rays[base], Pn[base], sgn * vc.pool_cone_deg), dist)
    # the base ray at other ranges: h(s)'s distance term w2 = 1 - d/d_max grows closer in,
    # the footprint (views per point, so pairs per point) grows farther out
    if len(base) and vc.selection == "reconstruct":
        r_lim = standoff(cfg)["range_limit_m"]
        for f in vc.pool_distance_factors:
            r = np.maximum(f * dist, cfg.drone.safety_distance_m)
            add(rays[base], r, (r < dist - 1e-6) if f < 1 else (r > dist + 1e-6) & (r <= r_lim))
    pool_c, pool_d, pool_s = (np.concatenate(x) for x in (pool_c, pool_d, pool_s))
    return pool_c, pool_d, pool_s, len(base)


def reachable_pool(pool_c: np.ndarray, pool_d: np.ndarray, pool_s: np.ndarray, n_base: int,
                   vm: VoxelMap, cfg: SkyplanConfig, fstats: dict, space=None):
    """Only candidates connected to every airport through safe space (counts into ``fstats``);
    also returns the reachability test (cameras -> bool) for later candidates. ``space``:
    :func:`airport_space` of ``vm`` when already built."""
    fs, sources, bad_airports = space or airport_space(vm, cfg)
    if bad_airports:
        fstats["unusable_airports"] = bad_airports
    reachable = reachability(fs, sources)
    reach = reachable(pool_c)
    fstats["unreachable_candidates"] = int((~reach).sum())
    lost = np.unique(pool_s[:n_base][~reach[:n_base]])
    fstats["unreachable_base_poses"] = int(len(lost))
    fstats["unreachable_replaced"] = int(np.isin(lost, pool_s[reach]).sum())
    return pool_c[reach], pool_d[reach], pool_s[reach], reachable


def cover_points(dense: np.ndarray, dense_n: np.ndarray, idx: np.ndarray, idx2: np.ndarray,
                 cfg: SkyplanConfig, geo: dict[str, float], within: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The surface points the selection covers: a finer even set than the view targets
    (``cover_density``), the densified targets included; ``within``: only these points."""
    vc = cfg.viewpoints
    if vc.cover_density > 1:
        cidx = even_subsample(_part(dense, within), geo["spacing_m"] / vc.cover_density,
                              seed=cfg.seed + 1, normals=_part(dense_n, within))
        cidx = cidx if within is None else within[cidx]
    else:
        cidx = idx
    cidx = np.union1d(cidx, idx2)                # densified targets are cover points too
    return dense[cidx], dense_n[cidx]


def select_views(obs, pool_c: np.ndarray, Q: np.ndarray, Qn: np.ndarray, cap: np.ndarray,
                 cfg: SkyplanConfig, geo: dict[str, float], n_fixed: int = 0,
                 more: np.ndarray | int = 0):
    """Selected pool indices, selection counts (views added for parallax; reconstruct: greedy
    picks and views removed after them), and the predicted h(s) (reconstruct).

    The first ``n_fixed`` pool views are chosen already (a replan's kept views): the
    selection adds to them and never drops one. Each point asks for min(capacity, k +
    ``cover_margin_views`` + ``more``) views (``more``: per point, the probe margin)."""
    vc, pl = cfg.viewpoints, cfg.planning
    demand = np.minimum(cap, pl.min_views + vc.cover_margin_views + more)
    n_par, h_pred, info = 0, None, {}
    fixed = np.arange(n_fixed)
    if vc.selection == "multicover":
        free = obs.view >= n_fixed
        got = np.bincount(obs.sample[~free], minlength=len(Q))
        sel = np.union1d(fixed, greedy_multicover(obs.view[free], obs.sample[free], len(pool_c),
                                                  len(Q), np.maximum(demand - got, 0)))
        sel, n_par = _parallax_fix(obs, sel, len(pool_c), len(Q), vc.min_parallax_deg)
    elif vc.selection == "reconstruct":
        voff = np.searchsorted(obs.view, np.arange(len(pool_c) + 1))
        sel, _, h_pred = reconstruct_greedy(voff, obs.sample, pool_c, Q, Qn, h_dmax(cfg, geo),
                                            demand, np.ones(len(Q)), vc.coverage_weight,
                                            vc.h_target, vc.h_min_gain, fixed=fixed,
                                            h_keep=vc.removal_h_keep or None,
                                            removal_tolerance=vc.removal_tolerance, info=info)
        sel = np.sort(sel)
    else:                                        # none, paper: every pose of the pool
        sel = np.arange(len(pool_c))
    return sel, {"parallax_added": int(n_par), **info}, h_pred


def cover_area(mesh: tuple[np.ndarray, np.ndarray], n_targets: int,
               geo: dict[str, float]) -> float:
    """Area of the fused mesh, else targets x spacing²."""
    v, t = mesh
    if len(t):
        return 0.5 * float(np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]],
                                                   v[t[:, 2]] - v[t[:, 0]]), axis=1).sum())
    return float(n_targets) * geo["spacing_m"] ** 2


@dataclass
class Bridges:
    """Bridge candidates generated for the view graph (appended after the pool)."""

    cams: np.ndarray
    axes: np.ndarray
    targets: np.ndarray
    normals: np.ndarray

    @classmethod
    def empty(cls) -> Bridges:
        return cls(*(np.zeros((0, 3)) for _ in range(4)))

    def __len__(self) -> int:
        return len(self.cams)

    def extend(self, other: Bridges) -> Bridges:
        return Bridges(*(np.concatenate([a, b]) for a, b in zip(
            (self.cams, self.axes, self.targets, self.normals),
            (other.cams, other.axes, other.targets, other.normals), strict=True)))


@dataclass
class GraphContext:
    """What the bridging stage needs of the plan: the cover points, the map, the ray scene,
    the reachability test, the stand-off geometry and the link rule's incidence limit."""

    Q: np.ndarray            # the graph's surface points (:func:`graph_points`)
    Qn: np.ndarray
    sample_area: float       # surface per point
    vm: VoxelMap
    scene: Any
    tol: float
    reachable: Any
    geo: dict[str, float]
    incidence_deg: float


def graph_observations(cams: np.ndarray, axes: np.ndarray, ctx: GraphContext,
                       cfg: SkyplanConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(view, sample (int32), range) of the cover points each view sees at the link rule's
    incidence (the full ``planning.incidence_max_deg``, not the planner's margin-reduced
    one)."""
    h, p = angles_from_direction(axes)
    o = observations(cams, h, p, cfg.camera, ctx.Q, ctx.Qn, ctx.geo["range_limit_m"],
                     ctx.incidence_deg, ctx.scene, ctx.tol, geometry=False)
    return o.view, o.sample, pair_ranges(cams, o.view, ctx.Q, o.sample)


def bridge_candidates(graph, sel: np.ndarray, cams: np.ndarray, axes: np.ndarray,
                      depth: np.ndarray, ctx: GraphContext, cfg: SkyplanConfig) -> Bridges:
    """New candidate views between each small component of the selection's view graph and
    the largest, grown from where the earlier rounds got to: each component's *frontier* is
    its views and every candidate joined to them through the whole graph
    (:func:`~skyplan.geometry.viewgraph.reach_labels`), likewise the largest's; per
    component the frontier pairs nearest in pose
    (:func:`~skyplan.geometry.viewgraph.anchor_pairs`) get interpolated poses
    (:func:`~skyplan.geometry.viewgraph.interpolate_poses`) and *orbits*: poses still aimed
    at one anchor's target, swung towards the other anchor by half the axis limit, twice
    (:func:`~skyplan.geometry.viewgraph.orbit_poses`; both ways). Each pose's axis is
    clamped into the gimbal range, the camera moved along it by the stand-off multiples
    ``repair_distance_factors``; the target is the graph point it sees (at the planning
    incidence) nearest the image centre. The first variant passing the planner's own pose
    checks (:func:`feasible`: altitude, gimbal, target in frame and below the incidence
    limit, free space, safety clearance, line of sight) and reachability is kept."""
    from skyplan.geometry.viewgraph import (
        anchor_pairs,
        interpolate_poses,
        orbit_poses,
        reach_labels,
    )
    from skyplan.geometry.visibility import first_hit

    vc = cfg.viewpoints
    rule = LinkRule.from_config(cfg)
    n = graph.n_views
    chosen = np.zeros(n, bool)
    chosen[sel] = True
    lab_sel, _ = induced(graph, chosen).components()
    a, b = anchor_pairs(cams[sel], axes[sel], depth[sel], lab_sel, rule, vc.bridge_anchors)
    a, b = sel[a], sel[b]
    # the frontiers: unselected candidates joined to a small component, not too near a view
    blocked = np.zeros(n, bool)
    if vc.bridge_min_spacing_m > 0:
        from scipy.spatial import cKDTree

        near = cKDTree(cams[sel]).query(cams, distance_upper_bound=vc.bridge_min_spacing_m)[0]
        blocked = np.isfinite(near) & ~chosen
    lab = reach_labels(graph, chosen, ~blocked)
    lab[(lab == 0) & ~chosen] = -1                 # the largest side: its chosen views
    lab[(lab > 0) & chosen] = -1                   # the small side: beyond its views
    fa, fb = anchor_pairs(cams, axes, depth, lab, rule, vc.bridge_anchors)
    a, b = np.r_[a, fa], np.r_[b, fb]
    if ctx.scene is None or not len(a):
        return Bridges.empty()
    dep = 0.5 * (depth[a] + depth[b])
    pos, ax, pair = interpolate_poses(cams[a], axes[a], cams[b], axes[b], dep, rule,
                                      vc.bridge_max_steps)
    ends = np.r_[a, b]
    hit = first_hit(ctx.scene, cams[ends], axes[ends])
    tgt = cams[ends] + np.where(np.isfinite(hit), hit, depth[ends])[:, None] * axes[ends]
    op, oa, opair = orbit_poses(tgt, cams[ends], cams[np.r_[b, a]], 0.5 * rule.max_axis_deg, 2)
    pos, ax = np.concatenate([pos, op]), np.concatenate([ax, oa])
    pair = np.r_[pair, opair % len(a)]
    return _checked_bridges(pos, ax, dep[pair], ctx, cfg)


def _checked_bridges(pos: np.ndarray, ax: np.ndarray, dep: np.ndarray, ctx: GraphContext,
                     cfg: SkyplanConfig) -> Bridges:
    """The bridge poses (``pos``, axis ``ax``, fallback range ``dep``) that pass, at the first
    of the stand-off multiples that works, the planner's pose checks and reachability."""
    from skyplan.geometry.visibility import first_hit

    dr, vc = cfg.drone, cfg.viewpoints
    if not len(pos):
        return Bridges.empty()
    ax = clamp_pitch(ax, dr.gimbal_pitch_min_deg, dr.gimbal_pitch_max_deg)
    r0 = first_hit(ctx.scene, pos, ax)
    r0 = np.where(np.isfinite(r0), r0, dep)
    done = np.zeros(len(pos), bool)
    out = [np.zeros((len(pos), 3)) for _ in range(3)]          # cams, targets, normals
    for f in dict.fromkeys([1.0, *vc.repair_distance_factors]):
        todo = np.flatnonzero(~done)
        if not len(todo):
            break
        c = pos[todo] + ((1.0 - f) * r0[todo])[:, None] * ax[todo]
        T, N, has = _centre_targets(c, ax[todo], ctx, cfg)
        ray = T - c
        ray /= np.maximum(np.linalg.norm(ray, axis=1), 1e-12)[:, None]
        ok = has.copy()
        ok[has] = feasible(c[has], T[has], ax[todo][has], ctx.vm, ctx.scene, cfg, ctx.tol,
                           N[has], None, ray[has])
        ok[ok] = ctx.reachable(c[ok])
        for o, x in zip(out, (c, T, N), strict=True):
            o[todo[ok]] = x[ok]
        done[todo[ok]] = True
    return Bridges(out[0][done], ax[done], out[1][done], out[2][done])


def _centre_targets(c: np.ndarray, ax: np.ndarray, ctx: GraphContext, cfg: SkyplanConfig
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per camera (position ``c``, axis ``ax``) the graph point it sees at the planning
    incidence nearest its image centre, that point's normal, and whether there is one."""
    h, p = angles_from_direction(ax)
    o = observations(c, h, p, cfg.camera, ctx.Q, ctx.Qn, ctx.geo["range_limit_m"],
                     cfg.planning.incidence_max_deg, ctx.scene, ctx.tol, geometry=False)
    v, s = o.view.astype(np.int64), o.sample.astype(np.int64)
    d = ctx.Q[s] - c[v]
    cos = np.einsum("nc,nc->n", d, ax[v]) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
    best = np.lexsort((s, -cos, v))                # per view: largest cos first (ties: index)
    first = best[np.r_[True, v[best][1:] != v[best][:-1]]] if len(v) else best
    T, N = np.zeros((len(c), 3)), np.zeros((len(c), 3))
    has = np.zeros(len(c), bool)
    T[v[first]], N[v[first]], has[v[first]] = ctx.Q[s[first]], ctx.Qn[s[first]], True
    return T, N, has


def graph_points(dense: np.ndarray, dense_n: np.ndarray, mesh: tuple[np.ndarray, np.ndarray],
                 cfg: SkyplanConfig, geo: dict[str, float],
                 given: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """The view graph's surface points: an even subset of the whole fused surface at
    ``spacing / graph_density`` (a link's shared area is counted on them, so they must be
    much finer than the 2 m² a link needs), their normals and the area each stands for
    (``given``: these points and normals, a replan's :func:`replan_graph_points`)."""
    if given is not None:
        return given[0], given[1], graph_area(mesh, len(given[0]), geo)
    f = cfg.viewpoints.graph_density
    gi = even_subsample(dense, geo["spacing_m"] / f, seed=cfg.seed + 3, normals=dense_n)
    return dense[gi], dense_n[gi], graph_area(mesh, len(gi), geo)


def graph_area(mesh: tuple[np.ndarray, np.ndarray], n: int, geo: dict[str, float]) -> float:
    """The surface each of ``n`` graph points stands for (the fused mesh's area over n)."""
    return cover_area(mesh, n, geo) / max(n, 1)


def replan_graph_points(dense: np.ndarray, dense_n: np.ndarray, vm: VoxelMap,
                        old_vm: VoxelMap, zone: np.ndarray, old, cfg: SkyplanConfig,
                        geo: dict[str, float]) -> tuple[np.ndarray, np.ndarray] | None:
    """A replan's view-graph points: the earlier plan's ``old`` (points, normals, drawn on
    ``old_vm``) outside :func:`~skyplan.geometry.change.unsettled` (the change ``zone`` and
    wherever a voxel's 3 x 3 x 3 neighbourhood changed state), extended evenly
    (:func:`~skyplan.geometry.sampling.even_extend`, the spacing and seed of
    :func:`graph_points`) over the fused points inside it. None (draw all anew) without
    earlier points or when the grids differ."""
    un = None if old is None else unsettled(old_vm, vm, zone)
    if un is None:
        return None
    keep = ~points_in_or_out(un, vm, old[0])
    fresh = np.flatnonzero(points_in_or_out(un, vm, dense))
    q, qn = old[0][keep], old[1][keep]
    gi = fresh[even_extend(q, qn, dense[fresh], dense_n[fresh],
                           geo["spacing_m"] / cfg.viewpoints.graph_density, cfg.seed + 3)]
    return np.concatenate([q, dense[gi]]), np.concatenate([qn, dense_n[gi]])


def with_bridges(pool: tuple, br: Bridges) -> tuple:
    """The pool arrays (cams, targets, normals, heading, pitch) with the bridges appended."""
    if not len(br):
        return pool
    bh, bp = angles_from_direction(br.axes)
    return tuple(np.concatenate(x) for x in zip(
        pool, (br.cams, br.targets, br.normals, bh, bp), strict=True))


def linkable_pool(pool: tuple, obs, cap: np.ndarray, ctx: GraphContext, cfg: SkyplanConfig,
                  n_fixed: int, fstats: dict):
    """Drop the candidates that see less surface than ``graph_min_view_m2`` (at least one
    view-graph link's ``graph_min_shared_m2``, counted at the link rule): no view could be
    linked to them, so structure from motion could not register their photos (the first
    ``n_fixed`` stay). Returns the pool arrays, the observations and capacity without them,
    and the graph observations (view, sample, range) of the kept pool (None: not applied)."""
    if cfg.viewpoints.selection not in ("reconstruct", "multicover") or not len(pool[0]):
        return pool, obs, cap, None
    gv, gs, gr = graph_observations(pool[0], pool[1], ctx, cfg)
    seen = np.bincount(gv, minlength=len(pool[0])) * ctx.sample_area
    vc = cfg.viewpoints
    keep = seen >= max(vc.graph_min_view_m2, vc.graph_min_shared_m2) - 1e-12
    keep[:n_fixed] = True
    fstats["unlinkable_candidates"] = int((~keep).sum())
    remap = np.cumsum(keep) - 1
    m = keep[obs.view]
    obs = type(obs)(remap[obs.view[m]].astype(np.int32),
                    *(None if a is None else a[m]
                      for a in (obs.sample, obs.range_m, obs.cos_inc, obs.ray)))
    g = keep[gv]
    return (tuple(a[keep] for a in pool), obs, np.bincount(obs.sample, minlength=len(cap)),
            (remap[gv[g]].astype(np.int32), gs[g], gr[g]))


def connect_views(sel: np.ndarray, pool_c: np.ndarray, pool_d: np.ndarray,
                  cfg: SkyplanConfig, ctx: GraphContext, gobs=None, obs=None,
                  n_fixed: int = 0) -> tuple[np.ndarray, Bridges, dict[str, Any]]:
    """Bridge views until the selection's view graph is one component.

    The graph links the pool's views at the full incidence limit (the rule that predicts
    SfM, docs/algorithms.md "View graph"). Each round adds the cheapest chains of pool
    candidates (:func:`~skyplan.geometry.viewgraph.bridge`, never within
    ``bridge_min_spacing_m`` of a chosen view); components still apart get generated bridge
    candidates (:func:`bridge_candidates`) for the next round. With the selection's
    observations ``obs`` (cover points), a component still apart whose every cover point
    keeps >= k views without it is dropped
    (:func:`~skyplan.geometry.viewgraph.drop_covered`; not the first ``n_fixed`` views).
    Returns the selection
    (indices into the pool followed by the generated bridges), the bridges and the stats
    (``_added``: the bridge views' indices, for their ids)."""
    vc = cfg.viewpoints
    if vc.selection in ("none", "paper") or not len(sel):
        return sel, Bridges.empty(), {}
    rule = LinkRule.from_config(cfg)
    sel = np.sort(sel)                 # viewpoint ids follow the pool order
    cams, axes, extra = pool_c, pool_d, Bridges.empty()
    gb = GraphBuilder(cams, axes, *(gobs or graph_observations(cams, axes, ctx, cfg)),
                      len(ctx.Q), rule, ctx.sample_area)

    def depth_of():
        return np.where(gb.count > 0, gb.mean_range(), ctx.geo["distance_m"])

    graph, depth = gb.graph, depth_of()
    sizes0 = induced(graph, np.isin(np.arange(len(cams)), sel)).components()[1]
    n0, sel0 = len(sel), sel
    generated = 0
    for rnd in range(vc.bridge_rounds + 1):
        budget = vc.bridge_views - (len(sel) - n0)
        if budget <= 0:
            break
        sel, left = bridge_views(graph, sel, budget, cams, vc.bridge_min_spacing_m)
        if left <= 1 or rnd == vc.bridge_rounds:
            break
        new = bridge_candidates(graph, sel, cams, axes, depth, ctx, cfg)
        if not len(new):
            break
        # only the new candidates' co-visibility rows and those they touch are formed
        graph = gb.extend(new.cams, new.axes, *graph_observations(new.cams, new.axes, ctx, cfg))
        cams, axes, depth = gb.cam, gb.axes, depth_of()
        extra = extra.extend(new)
        generated += len(new)
    n_drop = len(sel)
    if obs is not None and vc.bridge_drop_covered and vc.bridge_views > 0:
        sel = drop_covered(graph, sel, obs, n_fixed, cfg.planning.min_views)
    chosen = np.isin(np.arange(len(cams)), sel)
    added = np.setdiff1d(sel, sel0)
    return sel, extra, {
        "_added": added, "view_graph_incidence_deg": ctx.incidence_deg,
        "view_graph_components_before_bridging": int(len(sizes0)),
        "view_graph_sizes_before_bridging": sizes0.tolist()[:20],
        "bridge_candidates_generated": int(generated),
        "bridge_views_added": int(len(added)),
        "bridge_views_generated": int((added >= len(pool_c)).sum()),
        "stranded_views_dropped": int(n_drop - len(sel)),
        "view_graph": induced(graph, chosen).summary()}


def coverage_stats(obs, sel: np.ndarray, pool, cap: np.ndarray, area: float,
                   cfg: SkyplanConfig, geo: dict[str, float]) -> dict[str, Any]:
    """How well the selection covers the cover points, beside the paper's lower bounds
    (k·A/F with F the footprint at the stand-off, and with each selected view's own
    footprint at its range to its target: Σ_j F(d_j) / (k·A))."""
    pl = cfg.planning
    n_pool = len(pool[0])
    rng_sel = np.linalg.norm(pool[1][sel] - pool[0][sel], axis=1)
    chosen = np.zeros(n_pool, bool)
    chosen[sel] = True
    got = np.bincount(obs.sample[chosen[obs.view]], minlength=len(cap))
    fp = geo["footprint_w_m"] * geo["footprint_h_m"]
    k = pl.min_views
    return {
        "views_over_k_cover_bound": round(len(sel) / max(k * area / fp, 1e-9), 3),
        "views_over_k_cover_bound_at_view_ranges": round(
            float(np.sum(fp * (rng_sel / geo["distance_m"]) ** 2)) / max(k * area, 1e-9), 3),
        "selected_range_median_m": round(float(np.median(rng_sel)), 3) if len(sel) else 0.0,
        "coverable_points": int((cap > 0).sum()),
        "uncovered_points": int((cap == 0).sum()),
        "below_k_capacity": int(((cap > 0) & (cap < k)).sum()),
        "points_ge_k": int((got >= k).sum()),
        "points_ge_k_frac_of_coverable": float((got >= k).sum() / max(1, (cap > 0).sum())),
        "demand_met_frac": float((got >= np.minimum(cap, k)).mean()) if len(cap) else 1.0,
        "surface_area_m2": round(area, 3),
        "lower_bound_views_issue": round(area / (fp * (1 - pl.overlap_front)
                                                 * (1 - pl.overlap_side)) * k, 1),
        "lower_bound_views_k_cover": round(k * area / fp, 1),
    }


def probe_candidates(Q, Qn, cap, obs, pool_c, pool_d, pool_t, pool_n, heading, pitch,
                     cfg: SkyplanConfig, geo: dict[str, float], vm: VoxelMap, scene, tol,
                     reachable):
    """Undersides: candidates where only they can see.

    Cover points seen by fewer than k pool views (below eaves, in arcades and courtyards)
    get poses from the dense probe of :func:`skyplan.geometry.visibility.probe_poses`
    (every safe, gimbal-reachable, unoccluded camera in their incidence cone, from the
    safety distance to the GSD range), up to ``probe_views`` spread over each point's valid
    probes, kept only where ``reachable`` (connected to the airports, like the pool); their
    observations join the pool's.
    """
    vc, pl = cfg.viewpoints, cfg.planning
    low = np.flatnonzero(cap < pl.min_views)
    if len(low) == 0:
        return pool_c, pool_d, pool_t, pool_n, heading, pitch, obs, cap, 0
    pi, pc, pr = probe_poses(Q[low], Qn[low], vm, scene, cfg)
    dr = cfg.drone
    ax = clamp_pitch(pr, dr.gimbal_pitch_min_deg, dr.gimbal_pitch_max_deg)
    ok = in_frame(ax, pr, cfg) if vc.offaxis_aim else np.einsum("nc,nc->n", ax, pr) > 1 - 1e-9
    pi, pc, ax = pi[ok], pc[ok], ax[ok]
    ok = reachable(pc)
    pi, pc, ax = pi[ok], pc[ok], ax[ok]
    # up to probe_views per point, evenly over its valid probes (pi is sorted per chunk)
    order = np.argsort(pi, kind="stable")
    pi, pc, ax = pi[order], pc[order], ax[order]
    starts = np.searchsorted(pi, pi, side="left")
    cnt = np.bincount(pi, minlength=len(low))[pi]
    rank = np.arange(len(pi)) - starts
    step = np.maximum(cnt / vc.probe_views, 1.0)
    keep = np.floor(rank / step) != np.floor((rank - 1) / step)
    pi, pc, ax = pi[keep], pc[keep], ax[keep]
    if len(pi) == 0:
        return pool_c, pool_d, pool_t, pool_n, heading, pitch, obs, cap, 0
    h2, p2 = angles_from_direction(ax)
    o2 = observations(pc, h2, p2, cfg.camera, Q, Qn, geo["range_limit_m"],
                      pl.incidence_max_deg, scene, tol, geometry=obs.ray is not None)
    V = len(pool_c)
    cat = [np.concatenate([a, b]) if a is not None else None
           for a, b in ((obs.view, o2.view + V), (obs.sample, o2.sample),
                        (obs.range_m, o2.range_m), (obs.cos_inc, o2.cos_inc),
                        (obs.ray, o2.ray))]
    obs = type(obs)(cat[0].astype(np.int32), *cat[1:])
    cap = cap + np.bincount(o2.sample, minlength=len(Q))
    return (np.concatenate([pool_c, pc]), np.concatenate([pool_d, ax]),
            np.concatenate([pool_t, Q[low[pi]]]), np.concatenate([pool_n, Qn[low[pi]]]),
            np.concatenate([heading, h2]), np.concatenate([pitch, p2]), obs, cap, int(len(pi)))


def h_dmax(cfg: SkyplanConfig, geo: dict[str, float]) -> float:
    """d_max of h(s): reconstructability_dmax_factor x stand-off, default the GSD range."""
    f = cfg.viewpoints.reconstructability_dmax_factor
    return f * geo["d_gsd_m"] if f > 0 else geo["range_limit_m"]


def _parallax_fix(obs, sel: np.ndarray, n_views: int, n_samples: int, min_deg: float
                  ) -> tuple[np.ndarray, int]:
    """Add views for samples whose selected rays all lie within ``min_deg`` of each other."""
    if min_deg <= 0 or len(sel) == 0:
        return sel, 0
    chosen = np.zeros(n_views, bool)
    chosen[sel] = True
    m = chosen[obs.view]
    s_sel, r_sel = obs.sample[m], obs.ray[m]
    first = np.full((n_samples, 3), np.nan)
    order = np.argsort(s_sel, kind="stable")
    uniq, start = np.unique(s_sel[order], return_index=True)
    first[uniq] = r_sel[order][start]
    cos_min = math.cos(math.radians(min_deg))
    c = np.einsum("nc,nc->n", r_sel, first[s_sel])
    spread_ok = np.zeros(n_samples, bool)
    np.logical_or.at(spread_ok, s_sel, c <= cos_min)
    has = np.zeros(n_samples, bool)
    has[uniq] = True
    cand = ~chosen[obs.view] & has[obs.sample] & ~spread_ok[obs.sample]
    c2 = np.einsum("nc,nc->n", obs.ray, np.nan_to_num(first[obs.sample]))
    cand &= c2 <= cos_min
    if not cand.any():
        return sel, 0
    dem = np.zeros(n_samples, np.int64)
    dem[np.unique(obs.sample[cand])] = 1
    add = greedy_multicover(obs.view[cand], obs.sample[cand], n_views, n_samples, dem)
    return np.union1d(sel, add), int(len(add))


# --- incremental replanning (docs/algorithms.md, "Incremental replanning") ----------------
def previous_plan(ws: Workspace, cfg: SkyplanConfig, full: bool = False
                  ) -> tuple[ViewpointSet | None, str]:
    """The plan an incremental replan updates, or None and why a full plan is made."""
    if full:
        return None, "--full"
    if not cfg.viewpoints.incremental:
        return None, "viewpoints.incremental is off"
    man = read_manifest(ws, "viewpoints")
    if man is None or not ws.viewpoints.exists() or not ws.plan_map.exists():
        return None, "no earlier plan"
    if not settings_match(man, cfg, TABLE["viewpoints"].sections):
        return None, "settings or skyplan version changed since the earlier plan"
    if ws.rel(ws.plan_map) not in man.get("outputs", {}) or not files_match(ws, man, "outputs"):
        return None, "viewpoints.json or its map differ from what this step wrote"
    prev = ws.load_viewpoints()
    if prev.source != "skyplan" or any(v.normal is None for v in prev.viewpoints):
        return None, f"the earlier plan came from '{prev.source}'"
    return prev, ""


def _seen(cams: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, points: np.ndarray,
          cfg: SkyplanConfig, geo: dict[str, float], scene, voxel: float) -> np.ndarray:
    """Per view: whether one of ``points`` (voxel centres) or their voxels' corners is in
    frame, within the GSD range and in sight (a hit within 1.5 voxels before the point
    counts: the voxel's own surface). The corners catch a view whose frame edge cuts the
    voxel's surface but misses its centre."""
    corners = np.array(np.meshgrid(*[[-0.5, 0.5]] * 3, indexing="ij")).reshape(3, -1).T
    pts = np.concatenate([points, (points[:, None, :] + voxel * corners).reshape(-1, 3)])
    return any_seen(cams, yaw, pitch, cfg.camera, pts, np.zeros_like(pts),
                    geo["range_limit_m"], 180.0, scene, 1.5 * voxel, by_view=True)


def replan(dense: np.ndarray, dense_n: np.ndarray, vm: VoxelMap,
           mesh: tuple[np.ndarray, np.ndarray], cfg: SkyplanConfig, prev: ViewpointSet,
           old_vm: VoxelMap, space=None, old_graph=None) -> ViewpointsResult:
    """Update ``prev``, planned on ``old_vm``, to the map ``vm``.

    A view is kept when no changed voxel (:func:`skyplan.geometry.change.changed_mask`) is
    in its frame, within the GSD range and in sight, and it still passes the pose checks
    and reachability on the new map. The surface to plan again is the changed voxels and
    what the dropped views saw (one voxel around); :func:`plan` covers it around the kept
    views (fixed in the selection). Kept views keep their ids, new ones follow the largest.
    The view graph's points ``old_graph`` (the earlier plan's) are kept where the map is
    settled (:func:`replan_graph_points`).
    """
    inc_full = cfg.planning.incidence_max_deg      # the view graph's incidence limit
    cfg = planning_config(cfg)
    t0 = time.perf_counter()
    geo = standoff(cfg)
    scene = raycasting_scene(*mesh) if len(mesh[1]) else None
    tol = cfg.viewpoints.occlusion_tol_m or 0.5 * cfg.planning.voxel_size_m
    changed = changed_mask(old_vm, vm, cfg.viewpoints.change_tolerance_voxels)
    old = prev.viewpoints
    cams = prev.positions
    yaw = np.array([v.yaw_deg for v in old], float)
    pitch = np.array([v.pitch_deg for v in old], float)
    targets = np.array([v.target for v in old], float).reshape(-1, 3)
    normals = np.array([v.normal for v in old], float).reshape(-1, 3)
    axes = direction_from_angles(yaw, pitch)
    rays = targets - cams
    rays /= np.maximum(np.linalg.norm(rays, axis=1), 1e-12)[:, None]
    saw = _seen(cams, yaw, pitch, vm.centers(voxels_of(changed)), cfg, geo, scene,
                vm.voxel_size)
    ok = feasible(cams, targets, axes, vm, scene, cfg, tol, normals, None, rays, ROUNDING_DEG)
    space = space or airport_space(vm, cfg)
    reach = reachability(space[0], space[1])(cams)
    keep = ~saw & ok & reach
    drop = np.flatnonzero(~keep)
    # the surface within the tolerance band of a change belongs to it (and one voxel more:
    # a surface point's nearest voxel centre may be the free one in front of it)
    zone = dilate(changed, cfg.viewpoints.change_tolerance_voxels + 1)
    near = points_in(zone, vm, dense)
    rest = np.flatnonzero(~near)                  # what the dropped views saw elsewhere
    near[rest] = any_seen(cams[drop], yaw[drop], pitch[drop], cfg.camera, dense[rest],
                          dense_n[rest], geo["range_limit_m"], cfg.planning.incidence_max_deg,
                          scene, tol)
    region, _ = target_region(dense, dense_n, cfg, np.flatnonzero(near))
    t_change, t0 = time.perf_counter() - t0, time.perf_counter()
    graph = replan_graph_points(dense, dense_n, vm, old_vm, zone, old_graph, cfg, geo)
    t_graph = time.perf_counter() - t0
    kept = [old[i] for i in np.flatnonzero(keep)]
    first = max((v.id for v in old), default=-1) + 1
    if len(region):
        res = plan(dense, dense_n, vm, mesh, cfg, region,
                   Fixed(cams[keep], axes[keep], targets[keep], normals[keep]), first, space,
                   inc_full, graph)
        new, stats, graph = res.viewpoints.viewpoints, res.stats, res.graph
    else:
        new, stats = [], {"selected": len(kept), "timings_s": {}}
        if graph is None:
            graph = graph_points(dense, dense_n, mesh, cfg, geo)[:2]
    stats["timings_s"] = {"change": round(t_change, 4), **stats["timings_s"]}
    stats["timings_s"]["graph_points"] = round(t_graph + stats["timings_s"].get(
        "graph_points", 0.0), 4)
    stats["replan"] = {
        "mode": "incremental", "previous": len(old), "kept": len(kept),
        "removed": int(len(drop)), "added": len(new), "changed_voxels": int(changed.sum()),
        "removed_saw_change": int(saw.sum()), "removed_failed_checks": int((~ok).sum()),
        "removed_unreachable": int((ok & ~reach).sum()), "replanned_points": int(len(region)),
        "replanned_frac": round(len(region) / max(len(dense), 1), 4),
        "removed_ids": [old[i].id for i in drop], "added_ids": [v.id for v in new]}
    meta = {k: v for k, v in stats.items() if k != "timings_s"}
    vs = ViewpointSet(camera=cfg.camera, viewpoints=kept + new, source="skyplan", meta=meta)
    return ViewpointsResult(viewpoints=vs, stats=stats, graph=graph)


def plan_diff(prev: ViewpointSet | None, vs: ViewpointSet, reason: str) -> dict[str, Any]:
    """A full plan's diff to the earlier one: views with an identical pose count as kept."""
    if prev is None:
        return {"mode": "full", "reason": reason, "previous": 0, "kept": 0, "removed": 0,
                "added": len(vs.viewpoints)}

    def key(v: Viewpoint) -> tuple:
        return (*np.round(v.position, 6), round(v.yaw_deg, 4), round(v.pitch_deg, 4))

    before = {key(v) for v in prev.viewpoints}
    kept = sum(key(v) in before for v in vs.viewpoints)
    return {"mode": "full", "reason": reason, "previous": len(prev.viewpoints), "kept": kept,
            "removed": len(prev.viewpoints) - kept, "added": len(vs.viewpoints) - kept}


def _earlier(ws: Workspace) -> ViewpointSet | None:
    """The viewpoints a full plan replaces (None: none, or unreadable)."""
    try:
        return ws.load_viewpoints() if ws.viewpoints.exists() else None
    except InputError:
        return None


def run(ws: Workspace, cfg: SkyplanConfig | None = None, full: bool = False
        ) -> ViewpointsResult:
    """Plan ``WS/viewpoints.json`` (+ CSV) from ``WS/voxels/``: an incremental replan of the
    earlier plan when it qualifies (:func:`previous_plan`), else a full plan."""
    started = time.time()
    cfg = cfg or ws.load_config()
    check_fuse_outputs(ws)
    standoff(cfg)                      # infeasible GSD fails before any heavy work
    dense, dense_n = read_surface(ws)
    vm = ws.load_voxel_map()
    mesh = read_mesh(ws.voxel_mesh)
    prev, why = previous_plan(ws, cfg, full)
    if prev is not None:
        old_vm = ws.load_plan_map()
        space = airport_space(vm, cfg, ws.load_plan_roadmap(old_vm))
        res = replan(dense, dense_n, vm, mesh, cfg, prev, old_vm, space, ws.load_plan_graph())
    else:
        space = airport_space(vm, cfg)
        res = plan(dense, dense_n, vm, mesh, cfg, space=space)
        res.stats["replan"] = plan_diff(_earlier(ws), res.viewpoints, why)
        res.viewpoints.meta["replan"] = res.stats["replan"]
    if not res.viewpoints.viewpoints:
        raise InfeasibleError("no feasible viewpoint for any surface sample", str(ws.occupancy),
                              "check the safety distance, altitude and gimbal limits")
    ws.save_viewpoints(res.viewpoints)
    ws.save_plan_map()
    ws.save_plan_roadmap(space[0].tests)
    ws.save_plan_graph(*res.graph)
    res.stats["roadmap_edges_reused"] = space[0].edges_reused
    record(ws, "viewpoints", cfg, started, extra={"timings_s": res.stats["timings_s"]})
    s, d = res.stats, res.stats["replan"]
    diff = (f"{d['mode']} plan: {d['kept']} kept, {d['removed']} removed, {d['added']} added"
            + (f" ({d['reason']})" if d.get("reason") else
               f"; {d['changed_voxels']} voxels changed, {d['replanned_frac']:.0%} of the "
               "surface replanned"))
    if d["mode"] == "incremental":
        info(f"{len(res.viewpoints.viewpoints)} viewpoints, {diff}")
        return res
    info(f"{s['selected']} viewpoints (pool {s['pool']}, {s['samples']} samples, "
         f"{s['no_feasible_pose']} without a feasible pose, "
         f"{s['uncovered_points']} of {s['cover_points']} surface points unseen) "
         f"at d = {s['distance_m']:.2f} m, "
         f"GSD {s['gsd_m'] * 1000:.2f} mm, spacing {s['spacing_m']:.2f} m; {diff}")
    if s.get("view_graph"):
        g = s["view_graph"]
        info(f"view graph: {s['view_graph_components_before_bridging']} component(s) before "
             f"bridging, {g['components']} after {g['component_sizes'][:6]}; "
             f"{s['bridge_views_added']} bridge views ({s['bridge_views_generated']} generated), "
             f"{s.get('unlinkable_candidates', 0)} unlinkable candidates dropped")
    return res
