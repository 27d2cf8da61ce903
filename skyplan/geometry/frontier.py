"""Frontier exploration of an unknown scene by a fleet of scanning balls (paper §3.1, §3.3).

The planner sees the world only through ``sense(position, heading)``, which returns the
spherical depth frames the rig measures there; it never touches a mesh. Each flight leg:

1. the frames taken along the last leg are integrated into an :class:`ExplorationMap` — an
   :class:`~skyplan.geometry.occupancy.OccupancyGrid` (hits occupied, rays carved free, the rest
   unknown) plus, per occupied voxel, its quality-weighted observed area (the TSDF observation
   weight of :func:`~skyplan.geometry.tsdf.observation_weights` times each pixel's footprint);
2. view tasks are extracted inside the block: *frontiers* (known-free voxels next to unknown
   space that is not just the inside of an observed surface) and *under-observed surface*
   (occupied voxels seen from free space whose observed area is below
   ``explore.surface_weight``), grouped on ``task_cell_m`` cells; each task's view point is the
   nearest safe voxel to a point stepped back from it, with a line of sight to it;
3. the tasks are shared among the drones by the exact optimal transport of eq. 10 (as
   `assign`): cost = collision-free path length from the drone to the task + (E − e_u)·scale,
   capacities proportional to the remaining endurance e_u; the drone whose clock is earliest
   flies to the nearest task of its share along a shortest path through *known-free* space
   with the safety distance (:class:`~skyplan.geometry.paths.FreeSpace`, unknown = unsafe),
   sensing every ``sense_spacing_m``;
4. a drone goes home when no task is reachable with enough battery left to return; the
   exploration ends when every drone is home.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from skyplan.config import SkyplanConfig
from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN, VoxelMap, esdf_from_state
from skyplan.geometry.angles import heading_from_atan2
from skyplan.geometry.flight import DroneSpec, climb_height
from skyplan.geometry.occupancy import OccupancyGrid
from skyplan.geometry.paths import FreeSpace, polyline_length
from skyplan.geometry.stereo import depth_sigma
from skyplan.geometry.transport import capacities, solve_transport
from skyplan.geometry.tsdf import incidence_cosine, observation_weights

# a few mm off the round numbers the scenes are built on, so that no ray runs exactly along a
# mesh edge (as the scan path's)
JITTER = 1e-3 * np.array([np.sqrt(2.0), np.sqrt(3.0), np.sqrt(5.0)])
_FACE6 = ndimage.generate_binary_structure(3, 1)
_CUBE27 = np.ones((3, 3, 3), bool)
BUDGET_SLACK = 1.2  # roadmap distance estimates are inflated this much for the battery
MIN_CARVE_COS = 0.05  # as fuse: carving stops margin / cos before a hit, cos clamped here


@dataclass
class Frames:
    """The rig's frames at one position: z-depth (n, H, W) in metres (0 = nothing measured),
    no-return mask (ray saw nothing within range), shared intrinsics, ``world_T_cam`` (n, 4, 4)."""

    depth: np.ndarray
    no_return: np.ndarray
    K: np.ndarray
    world_T_cam: np.ndarray


SenseFn = Callable[[np.ndarray, float], Frames]


class ExplorationMap:
    """Incremental three-state map of what the fleet has observed, over a fixed grid."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, block_lo: np.ndarray,
                 block_hi: np.ndarray, cfg: SkyplanConfig):
        ex = cfg.explore
        self.cfg = cfg
        self.grid = OccupancyGrid(lo, hi, ex.voxel_m, border=2)
        self.grid.origin = self.grid.origin + JITTER  # view points are voxel centres
        self.vs = self.grid.voxel_size
        self.weight = np.zeros(self.grid.size, np.float32)
        idx = np.indices(self.grid.shape, sparse=True)
        c = [self.grid.origin[a] + idx[a] * self.vs for a in range(3)]
        self.block = ((c[0] >= block_lo[0]) & (c[0] <= block_hi[0]) & (c[1] >= block_lo[1]) &
                      (c[1] <= block_hi[1]) & (c[2] >= block_lo[2]) & (c[2] <= block_hi[2]))
        self.block = np.broadcast_to(self.block, self.grid.shape)
        self.range_m = float(cfg.scanner.max_range_m)
        self.best_m = float(cfg.scanner.best_range_m)
        self._box = (self.grid.origin + 0.5 * self.vs,  # ray ends stay a half voxel inside
                     self.grid.origin + (np.asarray(self.grid.shape) - 1.5) * self.vs)
        self.senses = 0

    def _exit(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter where each ray o + t d leaves the grid box (o inside)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo = (self._box[0] - o) / d
            t_hi = (self._box[1] - o) / d
        t = np.where(d > 0, t_hi, np.where(d < 0, t_lo, np.inf))
        return np.maximum(t.min(axis=1), 0.0)

    def integrate(self, fr: Frames) -> None:
        """Mark the hits occupied, add their observed area, carve the rays' free space."""
        cfg = self.cfg
        s = cfg.fuse.carve_stride_px
        n, h, w = fr.depth.shape
        K = fr.K
        vv, uu = np.meshgrid(np.arange(s // 2, h, s), np.arange(s // 2, w, s), indexing="ij")
        dc = np.stack([(uu.ravel() + 0.5 - K[0, 2]) / K[0, 0],
                       (vv.ravel() + 0.5 - K[1, 2]) / K[1, 1], np.ones(uu.size)], axis=1)
        scale = np.linalg.norm(dc, axis=1)
        k2 = float(depth_sigma(1.0, cfg.scanner))
        dirs, t_hit, hit, nret, contrib, cosv = [], [], [], [], [], []
        for k in range(n):
            d = fr.depth[k]
            z = d[vv, uu].ravel().astype(float)
            dirs.append((dc / scale[:, None]) @ fr.world_T_cam[k, :3, :3].T)
            t_hit.append(z * scale)
            hit.append(z > 0)
            nret.append(fr.no_return[k][vv, uu].ravel())
            if (d > 0).any():
                cos = incidence_cosine(d, K, cfg.fuse.normal_window_px)
                wgt = observation_weights(d, K, sigma_per_z2=k2,
                                          noise_floor_m=cfg.fuse.noise_floor_voxels *
                                          cfg.planning.voxel_size_m,
                                          min_incidence=cfg.fuse.min_incidence_weight, cos=cos)
                c, wp = cos[vv, uu].ravel(), wgt[vv, uu].ravel()
            else:
                c = wp = np.zeros(uu.size, np.float32)
            cosv.append(c)
            # quality-weighted area seen through the pixel block, in voxel faces
            contrib.append(wp * (z * z / (K[0, 0] * K[1, 1] * scale)) * s * s / self.vs ** 2)
        o = fr.world_T_cam[0, :3, 3]
        dirs, t_hit = np.concatenate(dirs), np.concatenate(t_hit)
        hit, nret = np.concatenate(hit), np.concatenate(nret) & ~np.concatenate(hit)
        contrib, cosv = np.concatenate(contrib), np.concatenate(cosv)
        # surfaces are mapped from hits within the best range (the noise grows as z^2 beyond);
        # farther hits only carve the free space before them
        z = t_hit / np.repeat(scale, n)
        good = hit & (z <= self.best_m)
        pts = o + dirs[good] * t_hit[good, None]
        self.grid.mark_occupied(pts)
        flat, inside = self.grid.flat_index(pts)
        self.weight += np.bincount(flat[inside], weights=contrib[good][inside],
                                   minlength=self.grid.size).astype(np.float32)
        t_exit = self._exit(o, dirs)
        margin = self.vs / np.maximum(cosv, MIN_CARVE_COS) + \
            cfg.fuse.carve_sigma * k2 * z * z * np.repeat(scale, n)
        t1_hit = np.minimum(t_hit - margin, t_exit)
        step = cfg.fuse.carve_step_voxels * self.vs
        zeros = np.zeros(len(dirs))
        self.grid.carve(o, dirs[hit], zeros[hit], t1_hit[hit], step, no_return=False)
        t1_nr = np.minimum(self.range_m, t_exit)
        self.grid.carve(o, dirs[nret], zeros[nret], t1_nr[nret], step, no_return=True)
        self.senses += 1

    def voxel_map(self) -> VoxelMap:
        st = self.grid.state()
        return VoxelMap(state=st, esdf=esdf_from_state(st, self.vs), origin=self.grid.origin,
                        voxel_size=self.vs)

    def stats(self, st: np.ndarray) -> dict:
        """Observed surface (m², voxel faces well observed) and free / unknown shares of the
        block."""
        b = self.block
        occ = (st == OCCUPIED) & b
        good = occ & (self.weight.reshape(st.shape) >= self.cfg.explore.surface_weight)
        nb = max(1, int(b.sum()))
        return {"observed_surface_m2": round(float(good.sum()) * self.vs ** 2, 3),
                "occupied_surface_m2": round(float(occ.sum()) * self.vs ** 2, 3),
                "free_fraction": round(float(((st == FREE) & b).sum()) / nb, 5),
                "unknown_fraction": round(float(((st == UNKNOWN) & b).sum()) / nb, 5)}


@dataclass
class Tasks:
    """View tasks: cell key, target (what is to be seen), view point, kind and gain."""

    keys: np.ndarray  # (T, 3) int cell index
    targets: np.ndarray  # (T, 3)
    views: np.ndarray  # (T, 3)
    kind: np.ndarray  # (T,) 0 frontier, 1 under-observed surface
    gain: np.ndarray  # (T,) voxels


def _neighbour_dir(mask: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Sum of unit offsets from each voxel of ``where`` (N, 3 indices) to its 6 neighbours in
    ``mask``."""
    out = np.zeros((len(where), 3))
    n = np.asarray(mask.shape)
    for a in range(3):
        for sgn in (-1, 1):
            q = where.copy()
            q[:, a] += sgn
            ok = (q[:, a] >= 0) & (q[:, a] < n[a])
            hit = np.zeros(len(q), bool)
            hit[ok] = mask[q[ok, 0], q[ok, 1], q[ok, 2]]
            out[hit, a] += sgn
    return out


def extract_tasks(emap: ExplorationMap, vm: VoxelMap, fs: FreeSpace, visits: dict
                  ) -> Tasks:
    """Frontier and under-observed surface tasks of the block, with safe visible view points."""
    ex, dr = emap.cfg.explore, emap.cfg.drone
    st, vs = vm.state, vm.voxel_size
    unknown, occ, free = st == UNKNOWN, st == OCCUPIED, st == FREE
    # unknown space that is not just the inside of an observed surface
    open_unknown = unknown & ~ndimage.binary_dilation(occ, _CUBE27) & emap.block
    frontier = free & ndimage.binary_dilation(open_unknown, _FACE6)
    weak = occ & emap.block & (emap.weight.reshape(st.shape) < ex.surface_weight) & \
        ndimage.binary_dilation(free, _FACE6)
    keys, targets, dirs, kinds, gains = [], [], [], [], []
    for kind, mask, toward in ((0, frontier, open_unknown), (1, weak, free)):
        idx = np.argwhere(mask)
        if not len(idx):
            continue
        pos = vm.centers(idx)
        d = _neighbour_dir(toward, idx)
        cell = np.floor(pos / ex.task_cell_m).astype(np.int64)
        ukey, inv, cnt = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
        inv = inv.ravel()
        big = cnt >= ex.min_task_voxels
        cen = np.stack([np.bincount(inv, pos[:, a]) for a in range(3)], 1) / cnt[:, None]
        dsum = np.stack([np.bincount(inv, d[:, a]) for a in range(3)], 1)
        keys.append(np.column_stack([ukey[big], np.full(big.sum(), kind)]))
        targets.append(cen[big])
        dirs.append(dsum[big])
        kinds.append(np.full(big.sum(), kind))
        gains.append(cnt[big])
    if not keys:
        return Tasks(*(np.zeros((0, 4), np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
                       np.zeros(0, int), np.zeros(0)))
    keys, targets = np.concatenate(keys), np.concatenate(targets)
    dirs, kinds, gains = np.concatenate(dirs), np.concatenate(kinds), np.concatenate(gains)
    open_ = np.array([visits.get(tuple(k), 0) < ex.max_visits for k in keys.tolist()], bool)
    keys, targets, dirs, kinds, gains = (a[open_] for a in (keys, targets, dirs, kinds, gains))
    # frontiers are viewed from the free side, stepped back; surface from its observed side
    u = dirs / np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-9)
    back = np.where(kinds == 0, -(dr.safety_distance_m + ex.clearance_margin_m + vs),
                    ex.view_distance_m)
    want = targets + u * back[:, None]
    views, ok = _snap_views(vm, fs, want, targets, fs.safety + ex.clearance_margin_m,
                            emap.cfg.scanner.best_range_m)
    return Tasks(keys=keys[ok], targets=targets[ok], views=views[ok], kind=kinds[ok],
                 gain=gains[ok].astype(float))


def _snap_views(vm: VoxelMap, fs: FreeSpace, want: np.ndarray, targets: np.ndarray,
                clear: float, reach: float, k: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Nearest safe voxel centre to each wanted view point that sees its target (no occupied
    voxel between) within ``reach``; (views, found mask)."""
    views = np.zeros_like(want)
    if not len(want):
        return views, np.zeros(0, bool)
    safe = (vm.state == FREE) & (vm.esdf - vm.margin >= clear)
    cand = vm.centers(np.argwhere(safe))
    cand = cand[(cand[:, 2] >= fs.z_min) & (cand[:, 2] <= fs.z_max)]
    if not len(cand):
        return views, np.zeros(len(want), bool)
    k = min(k, len(cand))
    _, ci = cKDTree(cand).query(want, k=k)
    ci = ci.reshape(len(want), k)
    p = cand[ci]  # (T, k, 3)
    seg = targets[:, None, :] - p
    dist = np.linalg.norm(seg, axis=2)
    m = max(2, int(np.ceil(reach / (0.5 * vm.voxel_size))))
    t = np.linspace(0.0, 1.0, m)
    pts = p[:, :, None, :] + t[None, None, :, None] * seg[:, :, None, :]
    occ = vm.state_at(pts.reshape(-1, 3)).reshape(len(want), k, m) == OCCUPIED
    # the target voxel itself (and its last half voxel) may be the surface to be seen
    near_end = dist[:, :, None] * (1.0 - t[None, None, :]) < vm.voxel_size
    visible = ~(occ & ~near_end).any(axis=2) & (dist <= reach)
    found = visible.any(axis=1)
    first = np.argmax(visible, axis=1)
    views = p[np.arange(len(want)), first]
    return views, found


@dataclass
class DroneRun:
    """One drone's exploration flight."""

    spec: DroneSpec
    top: np.ndarray  # top of the take-off column
    path: list[np.ndarray] = field(default_factory=list)
    clock_s: float = 0.0  # flight time so far (take-off and landing included)
    active: bool = True
    senses: int = 0
    tasks: int = 0
    stop: str = ""

    @property
    def length_m(self) -> float:
        return polyline_length(np.asarray(self.path)) if len(self.path) > 1 else 0.0


@dataclass
class ExplorationResult:
    drones: list[DroneRun]
    timeline: list[dict]
    legs: int
    region: tuple[np.ndarray, np.ndarray]
    block: tuple[np.ndarray, np.ndarray]
    final: dict


def _sample_leg(poly: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Sensing positions every ``spacing`` along a polyline (its end included), headings."""
    seg = np.diff(poly, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(ln)])
    total = cum[-1]
    if total <= 1e-9:
        return poly[-1:], np.zeros(1)
    s = np.append(np.arange(spacing, total, spacing), total)
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    f = (s - cum[i]) / np.maximum(ln[i], 1e-12)
    pts = poly[i] + seg[i] * f[:, None]
    head = heading_from_atan2(np.arctan2(seg[i, 1], seg[i, 0]))
    return pts, head


def way_home(fs: FreeSpace | None, flown: np.ndarray, tries: int = 4) -> np.ndarray | None:
    """The shortest known-safe way from the end of the ``flown`` polyline back to its start
    (the take-off column's top): a roadmap path to some flown vertex and the flown path back
    from there, or the flown path back to some vertex and a roadmap path on to the top (the
    direct roadmap path is the first kind at the top). Candidates go by their roadmap
    estimate, a few of each kind are tried; the whole flown path reversed (safe: it was
    flown through known-free space) when none exists. None: nothing to fly."""
    if len(flown) < 2:
        return None
    back = flown[::-1]
    if fs is None:
        return back
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(flown, axis=0), axis=1))])
    pos, top = flown[-1], flown[0]
    # kind 0: roadmap pos -> flown[k], then the flown path k -> 0
    # kind 1: the flown path from the end back to k, then roadmap flown[k] -> top
    est = [fs.distances(pos, flown) + cum, fs.distances(top, flown) + (cum[-1] - cum)]
    cand = sorted((float(e[k]), kind, k) for kind, e in enumerate(est)
                  for k in np.argsort(e, kind="stable")[:tries] if np.isfinite(e[k]))
    for cost, kind, k in cand:
        if cost >= cum[-1]:
            break
        if kind == 0:
            leg = fs.shortest_path(pos, flown[k])
            if leg is not None:
                return np.concatenate([leg, flown[k::-1][1:]])
        else:
            leg = fs.shortest_path(flown[k], top)
            if leg is not None:
                return np.concatenate([back[:len(flown) - k], leg[1:]])
    return back


def explore(sense: SenseFn, specs: list[DroneSpec], block: tuple[np.ndarray, np.ndarray],
            cfg: SkyplanConfig, progress: Callable[[int], None] | None = None
            ) -> ExplorationResult:
    """Explore the block with the fleet, seeing the world only through ``sense``."""
    ex, dr, rc = cfg.explore, cfg.drone, cfg.routing
    blo, bhi = (np.asarray(b, float) for b in block)
    runs = []
    for s in specs:
        top = s.airport + [0.0, 0.0, climb_height(s.airport, cfg, ex.voxel_m)] + JITTER
        runs.append(DroneRun(spec=s, top=top, path=[s.airport.copy(), top.copy()]))
    # the grid spans the block and every take-off column, with room to leave and return
    pad = dr.safety_distance_m + 2 * ex.voxel_m
    lo = np.minimum(blo, np.min([r.spec.airport for r in runs], axis=0) - pad)
    hi = np.maximum(bhi, np.max([r.top for r in runs], axis=0) + pad)
    lo[2] = min(blo[2], min(r.spec.airport[2] for r in runs)) - pad
    emap = ExplorationMap(lo, hi, blo, bhi, cfg)
    speed = {r.spec.id: r.spec.speed_mps for r in runs}

    def fly(run: DroneRun, poly: np.ndarray) -> None:
        if len(poly) < 2:
            return
        pts, head = _sample_leg(poly, ex.sense_spacing_m)
        for p, h in zip(pts, head, strict=True):
            emap.integrate(sense(p, float(h)))
            run.senses += 1
        run.path.extend(list(poly[1:]))
        run.clock_s += polyline_length(poly) / speed[run.spec.id]

    for r in runs:  # take off: climb the column, first look around
        r.clock_s = dr.takeoff_landing_s / 2 + float(np.linalg.norm(r.top - r.spec.airport)) / \
            r.spec.speed_mps
        emap.integrate(sense(r.top, 0.0))
        r.senses += 1
    visits: dict = {}
    timeline: list[dict] = []
    legs = 0

    def record(st: np.ndarray, n_tasks: int) -> None:
        entry = {"elapsed_s": round(max(r.clock_s for r in runs), 2),
                 "fleet_length_m": round(sum(r.length_m for r in runs), 2), "tasks": n_tasks}
        entry.update(emap.stats(st))
        timeline.append(entry)

    def go_home(run: DroneRun, fs: FreeSpace | None, reason: str) -> None:
        poly = way_home(fs, np.asarray(run.path[1:]))
        if poly is not None:
            fly(run, poly)
        run.path.append(run.spec.airport.copy())
        run.clock_s += float(np.linalg.norm(run.top - run.spec.airport)) / run.spec.speed_mps + \
            dr.takeoff_landing_s / 2
        run.active, run.stop = False, reason

    vm = emap.voxel_map()
    record(vm.state, 0)
    while any(r.active for r in runs):
        vm = emap.voxel_map()
        fs = FreeSpace(vm, dr.safety_distance_m,
                       dr.min_altitude_m, dr.max_altitude_m,
                       stride=rc.path_stride_voxels, max_nodes=rc.path_max_nodes,
                       step_m=rc.check_step_m)
        tasks = extract_tasks(emap, vm, fs, visits)
        active = [r for r in runs if r.active]
        run = min(active, key=lambda r: r.clock_s)
        if legs >= ex.max_legs:
            for r in active:
                go_home(r, fs, "leg cap")
            break
        if not len(tasks.views):
            go_home(run, fs, "no reachable frontier")
            record(vm.state, 0)
            continue
        # path lengths from every active drone to every task (and home, for the battery)
        dist = np.stack([fs.distances(r.path[-1], tasks.views) for r in active])
        home = fs.distances(run.top, tasks.views)
        left = np.array([r.spec.budget_first_s - r.clock_s - dr.takeoff_landing_s / 2
                         for r in active])
        reach = np.isfinite(dist)
        ok = reach.any(axis=0)
        label = np.full(len(tasks.views), -1)
        if ok.any():
            e_full = np.array([r.spec.nominal_s for r in active])
            e_now = np.maximum(left, 1e-3)
            # a drone that cannot reach a task (yet) gets it only when no other can take it
            far = 10.0 * float(dist[reach].max()) + 1e4
            cost = np.where(reach, dist, far)[:, ok] + \
                ((e_full - e_now) * rc.endurance_scale)[:, None]
            cap = capacities(np.ones(int(ok.sum())), e_now, rc.capacity_slack)
            label[ok] = solve_transport(cost, cap, np.ones(int(ok.sum()), np.int64)).labels
        a = active.index(run)
        sp = run.spec.speed_mps
        fits = reach[a] & ((BUDGET_SLACK * (dist[a] + home) + run.top[2] - run.spec.airport[2]) / sp
                            <= left[a])
        mine = np.flatnonzero(fits & (label == a))
        cand = mine if len(mine) else np.flatnonzero(fits)
        if not len(cand):
            go_home(run, fs, "battery" if reach[a].any() else "no reachable frontier")
            record(vm.state, len(tasks.views))
            continue
        t = int(cand[np.argmin(dist[a, cand])])
        poly = fs.shortest_path(run.path[-1], tasks.views[t])
        key = tuple(tasks.keys[t].tolist())
        visits[key] = visits.get(key, 0) + 1
        if poly is None:  # the roadmap estimate was too hopeful: try another task
            continue
        fly(run, poly)
        run.tasks += 1
        legs += 1
        record(emap.grid.state(), len(tasks.views))
        if progress:
            progress(legs)
    final_state = emap.grid.state()
    return ExplorationResult(drones=runs, timeline=timeline, legs=legs, region=(lo, hi),
                             block=(blo, bhi), final=emap.stats(final_state))
