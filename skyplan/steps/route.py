"""`skyplan route`: per drone a collision-free tour from its airport through its viewpoints and
back, split into battery sorties (paper §3.3, TSP).

Per drone, nodes are the top of its take-off column (the depot) and its viewpoints. Costs are
flight seconds: length / speed plus turning time between viewpoint attitudes. Lazy collision
costs: start from straight-line lengths (a lower bound), solve the tour with LKH-3, densely
check the edges the tour (and its sortie split) uses, replace blocked edges by the length of a
shortest path around obstacles, and repeat until the tour uses only checked edges. The tour is
then split optimally into sorties (:func:`skyplan.geometry.tsp.split_sorties`), in whichever
direction is faster. Transit points (path corners, airport, take-off column top) have
``viewpoint_id`` null and keep the previous waypoint's heading and pitch (the airport takes the
first viewpoint's), so the drone turns only on arriving at a viewpoint. The plan is checked by
:func:`skyplan.geometry.safety.check_routes` before anything is written; with the routes,
``WS/planned/`` gets the planned photos as a COLMAP text model (flight order, full resolution).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InfeasibleError, InputError, SafetyError
from skyplan.formats.images import planned_poses, write_colmap_text_model
from skyplan.formats.roadmap import EdgeTests
from skyplan.formats.routes import (
    DroneRoute,
    Routes,
    Sortie,
    Waypoint,
)
from skyplan.formats.voxels import VoxelMap
from skyplan.geometry.flight import (
    DroneSpec,
    climb_height,
    resolve_fleet,
    sortie_time,
    turn_time,
)
from skyplan.geometry.paths import FreeSpace, polyline_length
from skyplan.geometry.pinhole import Pinhole
from skyplan.geometry.safety import check_airport, check_routes, make_freespace, violation_summary
from skyplan.geometry.tsp import split_sorties, tour_coords, tour_matrix
from skyplan.pipeline import record
from skyplan.verdict import write_routes_validated
from skyplan.workspace import Workspace, atomic_dir


@dataclass
class DroneTask:
    spec: DroneSpec
    points: np.ndarray  # (n, 3)
    yaw: np.ndarray
    pitch: np.ndarray
    ids: list[int]


class _Edges:
    """Lazily checked costs between nodes: straight when safe, else a path around obstacles."""

    def __init__(self, P: np.ndarray, fs: FreeSpace, ids: list, drone: str, dense: bool):
        self.P = P
        self.fs = fs
        self.L = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2) if dense else None
        self.known: dict[tuple[int, int], np.ndarray] = {}
        self.ids = ids
        self.drone = drone
        self.n_blocked = 0

    def length(self, i: int, j: int) -> float:
        if self.L is not None:
            return float(self.L[i, j])
        poly = self.known.get((min(i, j), max(i, j)))
        return polyline_length(poly) if poly is not None else float(
            np.linalg.norm(self.P[i] - self.P[j]))

    def ensure(self, pairs: np.ndarray) -> bool:
        """Check unchecked pairs; True when some cost went up (a blocked straight segment)."""
        pairs = np.sort(np.asarray(pairs, int).reshape(-1, 2), axis=1)
        new = [tuple(p) for p in np.unique(pairs, axis=0).tolist()
               if tuple(p) not in self.known and p[0] != p[1]]
        if not new:
            return False
        a = np.array(new, int)
        ok = self.fs.segments_ok(self.P[a[:, 0]], self.P[a[:, 1]])
        changed = False
        blocked: dict[int, list[int]] = {}
        for (i, j), good in zip(new, ok, strict=True):
            if good:
                self.known[(i, j)] = self.P[[i, j]]
            else:
                blocked.setdefault(i, []).append(j)
        for i, js in blocked.items():
            polys = self.fs.shortest_paths(self.P[i], self.P[js])
            for j, poly in zip(js, polys, strict=True):
                if poly is None:
                    who = "the airport" if i == 0 else f"viewpoint {self.ids[i - 1]}"
                    raise InfeasibleError(f"viewpoint {self.ids[j - 1]} is unreachable from "
                                          f"{who} through safe space", f"route: drone {self.drone}",
                                          "check the voxel map; remove or move that viewpoint")
                self.known[(i, j)] = poly
                self.n_blocked += 1
                if self.L is not None:
                    self.L[i, j] = self.L[j, i] = polyline_length(poly)
                changed = True
        return changed

    def poly(self, i: int, j: int) -> np.ndarray:
        p = self.known[(min(i, j), max(i, j))]
        return p if i <= j else p[::-1]


def sortie_cap(cfg: SkyplanConfig) -> int | None:
    """Most viewpoints one sortie may hold so its mission file fits every configured app's
    waypoint limit (one file per battery sortie): the smallest limit, less the take-off column's
    two waypoints and a 10 % reserve for the transit waypoints of detours (export checks the
    real count and refuses a file over its limit)."""
    from skyplan.missions import FLYABLE
    from skyplan.missions.plan import format_limits

    fly = [f for f in cfg.export.formats if f in FLYABLE]
    if not fly:
        return None
    lim = min(format_limits(cfg, f).max_waypoints for f in fly)
    return max(int(0.9 * lim) - 2, 1)


def build_sortie(task: DroneTask, edges: _Edges, nodes: list[int], top: np.ndarray,
                 cfg: SkyplanConfig) -> Sortie:
    """Waypoints of one sortie through ``nodes`` (0: the take-off column top), from the
    airport and back; transit points keep the previous viewpoint's attitude."""
    ap, P = task.spec.airport, edges.P
    first = nodes[1] - 1
    att = (float(task.yaw[first]), float(task.pitch[first]))
    wps = [Waypoint(tuple(ap), None, *att), Waypoint(tuple(top), None, *att)]
    for a, b in zip(nodes[:-1], nodes[1:], strict=False):
        poly = edges.poly(a, b)
        for q in poly[1:-1]:
            wps.append(Waypoint(tuple(q), None, *att))
        if b == 0:
            wps.append(Waypoint(tuple(top), None, *att))
        else:
            att = (float(task.yaw[b - 1]), float(task.pitch[b - 1]))
            wps.append(Waypoint(tuple(P[b]), int(task.ids[b - 1]), *att))
    wps.append(Waypoint(tuple(ap), None, *att))
    pos = np.array([w.position for w in wps])
    length, dur = sortie_time(pos, np.array([w.yaw_deg for w in wps]),
                              np.array([w.pitch_deg for w in wps]), len(nodes) - 2,
                              task.spec.speed_mps, cfg.drone)
    return Sortie(waypoints=wps, length_m=length, duration_s=dur)


def plan_drone(task: DroneTask, vm: VoxelMap, cfg: SkyplanConfig, fs: FreeSpace) -> DroneRoute:
    """Tour, collision-free legs and sorties of one drone."""
    dc, rc = cfg.drone, cfg.routing
    spec = task.spec
    h = check_airport(spec, vm, cfg, fs)
    ap = spec.airport
    top = ap + [0.0, 0.0, h]
    if len(task.points) == 0:
        return DroneRoute(id=spec.id, airport=tuple(ap), sorties=[],
                          battery_swap_s=rc.battery_swap_s)
    P = np.vstack([top[None], task.points])
    n = len(P)
    v = spec.speed_mps
    use_matrix = n <= rc.tsp_matrix_max
    edges = _Edges(P, fs, task.ids, spec.id, use_matrix)
    rot = None
    if use_matrix:
        rot = np.zeros((n, n))
        rot[1:, 1:] = turn_time(task.yaw[:, None], task.pitch[:, None], task.yaw[None, :],
                                task.pitch[None, :], dc)
    service = np.full(n - 1, dc.capture_s)

    def split_for(seq: np.ndarray):
        step = np.zeros(0)
        if len(seq) > 1:
            lens = np.array([edges.length(a, b) for a, b in zip(seq[:-1], seq[1:], strict=True)])
            step = lens / v + turn_time(task.yaw[seq[:-1] - 1], task.pitch[seq[:-1] - 1],
                                        task.yaw[seq[1:] - 1], task.pitch[seq[1:] - 1], dc)
        to_dep = (np.array([edges.length(0, b) for b in seq]) + h) / v
        return split_sorties(to_dep, step, service, dc.takeoff_landing_s, spec.budget_first_s,
                             spec.budget_full_s, rc.battery_swap_s,
                             ids=[task.ids[i - 1] for i in seq], max_nodes=sortie_cap(cfg))

    seq = None
    for _ in range(rc.lazy_iters):
        if use_matrix:
            order = tour_matrix(edges.L / v + rot, rc.tsp_runs, rc.tsp_max_trials, cfg.seed)
        elif seq is None:
            order = tour_coords(P, rc.tsp_runs, rc.tsp_max_trials, cfg.seed)
        else:
            break  # large tours: one solve, blocked edges repaired by paths (no re-solve)
        seq = order[1:]
        changed = edges.ensure(np.stack([seq[:-1], seq[1:]], axis=1)) if len(seq) > 1 \
            else False
        while True:  # the split's depot legs must be checked too
            best = None
            for cand in (seq, seq[::-1]):
                sp = split_for(cand)
                if best is None or sp.total_s < best[1].total_s - 1e-9:
                    best = (cand, sp)
            ends = [(0, best[0][i]) for r in best[1].ranges for i in r]
            if not edges.ensure(np.array(ends)):
                break
            changed = True
        if not changed:
            break
    # every leg of the chosen tour and every depot leg of its split has been checked in the
    # last round (also when the loop stopped on its iteration limit)
    seq, sp = best
    sorties = [build_sortie(task, edges, [0, *seq[i0:i1 + 1].tolist(), 0], top, cfg)
               for i0, i1 in sp.ranges]
    route = DroneRoute(id=spec.id, airport=tuple(float(x) for x in ap), sorties=sorties,
                       battery_swap_s=rc.battery_swap_s, initial_swap=sp.initial_swap)
    route._stats = {"blocked_edges": edges.n_blocked}  # type: ignore[attr-defined]
    return route


def plan_routes(tasks: list[DroneTask], vm: VoxelMap, cfg: SkyplanConfig,
                fs: FreeSpace | None = None) -> Routes:
    """Plan all drones (no file I/O). Raises on unsafe viewpoints or airports."""
    fs = fs or make_freespace(vm, cfg)
    for t in tasks:
        if len(t.points) == 0:
            continue
        bad = np.nonzero(~fs.point_ok(t.points))[0]
        if len(bad):
            k = int(bad[0])
            p = t.points[k]
            c = float(vm.clearance(p[None])[0])
            where = f"viewpoint {t.ids[k]} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"
            if c < fs.safety:
                what = (f"{where} is inside an obstacle or unknown space, or too close to it "
                        f"(clearance {c:.2f} m < safety {cfg.drone.safety_distance_m} m)")
            else:
                what = (f"{where} is outside the altitude limits [{cfg.drone.min_altitude_m}, "
                        f"{cfg.drone.max_altitude_m}] m")
            raise InputError(what, "viewpoints.json", "rerun `skyplan viewpoints` or remove it")
        dc = cfg.drone
        bad = np.nonzero((t.pitch < dc.gimbal_pitch_min_deg - 1e-6) |
                         (t.pitch > dc.gimbal_pitch_max_deg + 1e-6) | ~np.isfinite(t.yaw))[0]
        if len(bad):
            k = int(bad[0])
            raise InputError(f"viewpoint {t.ids[k]} has pitch {t.pitch[k]:.1f}° outside the gimbal "
                             f"limits [{dc.gimbal_pitch_min_deg}, {dc.gimbal_pitch_max_deg}]",
                             "viewpoints.json", "rerun `skyplan viewpoints` with this drone")
    drones = [plan_drone(t, vm, cfg, fs) for t in tasks]
    blocked = sum(getattr(d, "_stats", {}).get("blocked_edges", 0) for d in drones)
    return Routes(drones=drones, meta={
        "engine": "LKH-3 (elkai), lazy collision-free legs, optimal sortie split",
        "blocked_edges": blocked, "path_queries": fs.n_queries,
        "safety_distance_m": cfg.drone.safety_distance_m,
        "takeoff_height_m": {t.spec.id: round(climb_height(t.spec.airport, cfg, vm.voxel_size), 3)
                             for t in tasks}})


@dataclass
class RouteResult:
    n_drones: int
    n_sorties: int
    n_waypoints: int
    n_transit: int
    makespan_s: float
    length_m: float


def tasks_from_workspace(ws: Workspace, cfg: SkyplanConfig) -> tuple[list[DroneTask], list[int]]:
    """Drone tasks from ``assignment.json`` + ``viewpoints.json``, with consistency checks."""
    vs = ws.load_viewpoints()
    asg = ws.load_assignment()
    specs = resolve_fleet(cfg, len(asg.drones))
    by_spec = {s.id: s for s in specs}
    byid = vs.by_id()
    counts = Counter(i for d in asg.drones for i in d.viewpoint_ids)
    for vid, c in counts.items():
        if vid not in byid:
            raise InputError(f"viewpoint {vid} of the assignment is not in viewpoints.json",
                             str(ws.assignment), "rerun `skyplan assign`")
        if c > 1:
            raise InputError(f"viewpoint {vid} is assigned {c} times", str(ws.assignment),
                             "rerun `skyplan assign`")
    missing = [i for i in vs.ids if i not in counts]
    if missing:
        raise InputError(f"viewpoint {missing[0]} of viewpoints.json is not assigned to any drone",
                         str(ws.assignment), "rerun `skyplan assign`")
    tasks = []
    for d in asg.drones:
        spec = by_spec.get(d.id)
        if spec is None:
            raise InputError(f"drone {d.id} of the assignment is not in the fleet",
                             str(ws.assignment), "rerun `skyplan assign` after fleet changes")
        vps = [byid[i] for i in d.viewpoint_ids]
        tasks.append(DroneTask(spec=spec,
                               points=np.array([v.position for v in vps], float).reshape(-1, 3),
                               yaw=np.array([v.yaw_deg for v in vps], float),
                               pitch=np.array([v.pitch_deg for v in vps], float),
                               ids=[int(v.id) for v in vps]))
    return tasks, list(counts)


def plan_roadmap(ws: Workspace, vm: VoxelMap, cfg: SkyplanConfig) -> EdgeTests | None:
    """The roadmap edge tests `viewpoints` ran for its reachability on this very map with
    these settings (its manifest fresh — config, with the drone and the roadmap's settings,
    and files — and its plan map the occupancy map ``vm`` was read from), for
    :class:`~skyplan.geometry.paths.FreeSpace` to reuse instead of testing the same lattice
    edges again; None otherwise (the roadmap is then tested afresh)."""
    from skyplan.fileio import file_digest
    from skyplan.pipeline import TABLE

    if not (ws.plan_roadmap.exists() and ws.plan_map.exists()
            and TABLE["viewpoints"].is_fresh(ws, cfg)
            and file_digest(ws.plan_map) == file_digest(ws.occupancy)):
        return None
    return ws.load_plan_roadmap(vm)


def run(ws: Workspace, cfg: SkyplanConfig) -> RouteResult:
    """Read assignment, viewpoints and voxel map; write ``routes.json`` (and the matching
    ``validation.json``) only when the independent check passes."""
    started = time.time()
    tasks, ids = tasks_from_workspace(ws, cfg)
    vm = ws.load_voxel_map()
    routes = plan_routes(tasks, vm, cfg, make_freespace(vm, cfg, plan_roadmap(ws, vm, cfg)))
    viol = check_routes(routes, vm, cfg, ids)
    if viol:
        raise SafetyError(f"planned routes fail validation ({violation_summary(viol)})", "route",
                          "nothing was written; report this as a bug")
    write_routes_validated(ws, cfg, routes)
    with atomic_dir(ws.plan_model) as tmp:  # the planned photos as a COLMAP model
        write_colmap_text_model(tmp, planned_poses(routes, Pinhole.from_config(cfg.camera)))
    record(ws, "route", cfg, started)
    n_wp = sum(len(s.waypoints) for d in routes.drones for s in d.sorties)
    n_tr = sum(1 for d in routes.drones for s in d.sorties for w in s.waypoints
               if w.viewpoint_id is None)
    return RouteResult(n_drones=len(routes.drones),
                       n_sorties=sum(len(d.sorties) for d in routes.drones), n_waypoints=n_wp,
                       n_transit=n_tr, makespan_s=routes.makespan_s,
                       length_m=sum(d.length_m for d in routes.drones))
