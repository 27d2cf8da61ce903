"""`skyplan assign`: share the viewpoints among the drones (paper §3.3, eq. 10).

1. Work (mass) of each viewpoint: ``capture_s`` plus a local travel estimate (mean distance to
   its ``mass_neighbours`` nearest viewpoints at cruise speed).
2. Eq. 10 as exact optimal transport: cost per unit of work from drone u to viewpoint v is
   ``|airport_u − v| + (E_u − e_u)·scale``; capacities proportional to the remaining endurance
   e_u with ``capacity_slack`` head-room; pairs a full battery cannot serve out and back are no
   arcs. Solved by min-cost flow (:mod:`skyplan.geometry.transport`).
   ``allocation: eq10`` stops before this: eq. 10 exactly as the paper writes it, with no
   capacities, i.e. each viewpoint goes to the drone of least ``|airport_u − v| + (E_u −
   e_u)·scale`` (no balancing, no steps 3–4; for comparison with the default).
3. ``allocation: compact``: keep each drone's amount of work, make its share contiguous by
   capacity-constrained clustering iterated with transport.
4. Makespan re-balancing: estimate every drone's time from a real tour (LKH, Euclidean, with
   turning) split into battery sorties, give each drone work in proportion to the rate it
   achieved, re-cluster, keep the allocation with the smallest makespan.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from skyplan.config import SkyplanConfig
from skyplan.errors import InfeasibleError, InputError
from skyplan.formats.routes import Assignment, DroneAssignment, write_assignment
from skyplan.formats.viewpoints import ViewpointSet
from skyplan.geometry.flight import DroneSpec, climb_height, resolve_fleet, turn_time
from skyplan.geometry.transport import capacities, centroids, compact_territories, solve_transport
from skyplan.geometry.tsp import morton_order, split_sorties, tour_coords
from skyplan.pipeline import record
from skyplan.workspace import Workspace

MASS_UNIT_S = 0.1  # integer transport mass unit


@dataclass
class AllocationInput:
    points: np.ndarray  # (V, 3)
    yaw: np.ndarray
    pitch: np.ndarray
    mass_s: np.ndarray  # (V,)
    specs: list[DroneSpec]


@dataclass
class Allocation:
    labels: np.ndarray
    method: str
    times_s: np.ndarray  # per drone, estimated
    meta: dict = field(default_factory=dict)


def viewpoint_masses(points: np.ndarray, cfg: SkyplanConfig, speed: float) -> np.ndarray:
    """Work (s) to serve each viewpoint: capture time plus a local travel estimate."""
    n = len(points)
    k = min(cfg.routing.mass_neighbours, n - 1)
    if k <= 0:
        return np.full(n, cfg.drone.capture_s)
    d, _ = cKDTree(points).query(points, k=k + 1)
    return cfg.drone.capture_s + d[:, 1:].mean(axis=1) / speed


def reach_mask(inp: AllocationInput, cfg: SkyplanConfig, voxel: float, ids) -> np.ndarray:
    """(U, V): drone u can serve viewpoint v alone on a full battery (Euclidean out and back)."""
    dc = cfg.drone
    ok = np.zeros((len(inp.specs), len(inp.points)), bool)
    for u, s in enumerate(inp.specs):
        top = s.airport + [0.0, 0.0, climb_height(s.airport, cfg, voxel)]
        d = np.linalg.norm(inp.points - top, axis=1) + (top[2] - s.airport[2])
        t = dc.takeoff_landing_s + 2 * d / s.speed_mps + dc.capture_s
        ok[u] = t <= s.budget_full_s
    bad = np.nonzero(~ok.any(axis=0))[0]
    if len(bad):
        v = int(bad[0])
        dmin = min(float(np.linalg.norm(inp.points[v] - s.airport)) for s in inp.specs)
        raise InfeasibleError(f"viewpoint {ids[v]} is {dmin:.0f} m from the nearest airport: "
                              "out and back takes longer than a full battery (minus reserve)",
                              "assign", "add an airport nearer to it or a drone with more "
                              "endurance")
    return ok


def estimate_times(inp: AllocationInput, labels: np.ndarray, cfg: SkyplanConfig,
                   voxel: float, which=None, base: np.ndarray | None = None) -> np.ndarray:
    """Each drone's time for its share: Euclidean LKH tour with turning, optimal sortie split.
    ``which``: only these drones (the others are copied from ``base``)."""
    dc, rc = cfg.drone, cfg.routing
    out = np.zeros(len(inp.specs)) if base is None else np.array(base, float, copy=True)
    for u, s in enumerate(inp.specs):
        if which is not None and u not in which:
            continue
        out[u] = 0.0
        idx = np.nonzero(labels == u)[0]
        if len(idx) == 0:
            continue
        ch = climb_height(s.airport, cfg, voxel)
        top = s.airport + [0.0, 0.0, ch]
        pts = np.vstack([top[None], inp.points[idx]])
        if len(pts) <= rc.estimate_lkh_max:
            order = tour_coords(pts, runs=1, max_trials=min(rc.tsp_max_trials, 30),
                                seed=cfg.seed)
            seq = order[1:] - 1
        else:  # very large shares: a space-filling-curve order (same bias for every drone)
            seq = morton_order(inp.points[idx])
        p = inp.points[idx[seq]]
        step = np.linalg.norm(np.diff(p, axis=0), axis=1) / s.speed_mps + \
            turn_time(inp.yaw[idx[seq]][:-1], inp.pitch[idx[seq]][:-1],
                      inp.yaw[idx[seq]][1:], inp.pitch[idx[seq]][1:], dc)
        to_dep = (np.linalg.norm(p - top, axis=1) + ch) / s.speed_mps
        sp = split_sorties(to_dep, step, np.full(len(p), dc.capture_s), dc.takeoff_landing_s,
                           s.budget_first_s, s.budget_full_s, rc.battery_swap_s,
                           ids=idx[seq])
        out[u] = sp.total_s
    return out


def _boundary_move(inp: AllocationInput, m: np.ndarray, labels: np.ndarray, times: np.ndarray,
                   rate: np.ndarray, allowed: np.ndarray, airports: np.ndarray):
    """Move half the time gap's worth of work from the slowest drone to the faster of its two
    nearest territories, taking the viewpoints nearest that territory. None if impossible."""
    U = len(times)
    if U < 2:
        return None
    u = int(np.argmax(times))
    c = centroids(inp.points, m.astype(float), labels, U, airports)
    order = [w for w in np.argsort(np.linalg.norm(c - c[u], axis=1)) if w != u][:2]
    w = int(min(order, key=lambda k: times[k]))
    if times[w] >= times[u]:
        return None
    mine = np.nonzero((labels == u) & allowed[w])[0]
    if len(mine) <= 1:
        return None
    gap_mass = 0.5 * (times[u] - times[w]) * rate[u]
    pref = np.linalg.norm(inp.points[mine] - c[w], axis=1) - \
        np.linalg.norm(inp.points[mine] - c[u], axis=1)
    srt = mine[np.argsort(pref)]
    k = int(np.searchsorted(np.cumsum(m[srt]), gap_mass)) + 1
    k = min(max(k, 1), len(srt) - 1)
    new = labels.copy()
    new[srt[:k]] = w
    return new, {u, w}


def rebalance_times(inp: AllocationInput, cfg: SkyplanConfig, voxel: float, method: str,
                    rounds: int, cost: np.ndarray, m: np.ndarray, allowed: np.ndarray,
                    A: np.ndarray, labels: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, list[float], int]:
    """Step 4: re-balance ``labels`` towards equal flight times (estimated from real tours);
    the best labels, their times, the makespan after every estimate and the boundary moves."""
    rc = cfg.routing
    U = len(inp.specs)
    allowed_arg = None if allowed.all() else allowed
    best_labels = labels
    times = estimate_times(inp, labels, cfg, voxel)
    best_times = times
    history = [round(float(times.max()), 2)]
    alpha = 0.5  # step towards the equal-time target; halved after a round that did not help
    moves = 0
    tried = {hash(best_labels.tobytes())}  # allocations already estimated: never twice
    for _ in range(rounds):
        load = np.bincount(best_labels, weights=m, minlength=U)
        rate = np.where(best_times > 0, load / np.maximum(best_times, 1e-9), np.nan)
        fill = np.nanmedian(rate) if np.isfinite(rate).any() else 1.0
        rate = np.where(np.isfinite(rate), rate, fill)
        improved = False
        if alpha > 1e-3:  # (a) global: shares proportional to the achieved rates, re-clustered
            target = rate / rate.sum() * m.sum()
            cap = capacities(m, (1 - alpha) * load + alpha * target, 0.0) + 1
            if method == "compact":
                labels, _ = compact_territories(inp.points, m, best_labels, cap, allowed_arg,
                                                max(1, rc.compact_iters), A)
            else:
                labels = solve_transport(cost, cap, m, allowed_arg).labels
            key = hash(labels.tobytes())
            if key not in tried:
                tried.add(key)
                times = estimate_times(inp, labels, cfg, voxel)
                history.append(round(float(times.max()), 2))
                if times.max() < best_times.max() - 1e-9:
                    best_labels, best_times, improved = labels, times, True
            if not improved:
                alpha *= 0.5
        if not improved:  # (b) local: move boundary work from the slowest drone to a neighbour
            cand = _boundary_move(inp, m, best_labels, best_times, rate, allowed, A)
            if cand is not None and hash(cand[0].tobytes()) not in tried:
                labels, pair = cand
                tried.add(hash(labels.tobytes()))
                times = estimate_times(inp, labels, cfg, voxel, which=pair, base=best_times)
                history.append(round(float(times.max()), 2))
                if times.max() < best_times.max() - 1e-9:
                    best_labels, best_times, improved = labels, times, True
                    moves += 1
        if not improved and alpha <= 1e-3:
            break
    return best_labels, best_times, history, moves


def allocate(inp: AllocationInput, cfg: SkyplanConfig, voxel: float = 0.25, ids=None,
             method: str | None = None, rebalance: int | None = None) -> Allocation:
    """The whole allocation (steps 2–4 of the module docstring)."""
    rc = cfg.routing
    method = method or rc.allocation
    rebalance = rc.rebalance_iters if rebalance is None else rebalance
    ids = list(range(len(inp.points))) if ids is None else ids
    specs = inp.specs
    U = len(specs)
    allowed = reach_mask(inp, cfg, voxel, ids)
    m = np.maximum(1, np.rint(inp.mass_s / MASS_UNIT_S)).astype(np.int64)
    E = np.array([s.nominal_s for s in specs])
    e = np.array([s.current_s for s in specs])
    A = np.stack([s.airport for s in specs])
    D = np.linalg.norm(inp.points[None, :, :] - A[:, None, :], axis=2)
    cost = D + ((E - e) * rc.endurance_scale)[:, None]
    if method == "eq10":  # as the paper writes it: each viewpoint to its cheapest drone
        labels = np.where(allowed, cost, np.inf).argmin(axis=0)
        return Allocation(labels=labels, method="eq10-as-written",
                          times_s=estimate_times(inp, labels, cfg, voxel),
                          meta={"objective": float((cost[labels, np.arange(len(labels))]
                                                    * m).sum() * MASS_UNIT_S)})
    t0 = time.perf_counter()
    cap = capacities(m, e, rc.capacity_slack)
    allowed_arg = None if allowed.all() else allowed
    res = solve_transport(cost, cap, m, allowed_arg)
    meta = {"ot_wall_s": round(time.perf_counter() - t0, 4),
            "transport_objective": res.objective * MASS_UNIT_S, "n_split": res.n_split}
    labels = res.labels
    if method == "compact" and rc.compact_iters > 0:
        load = np.bincount(labels, weights=m, minlength=U).astype(np.int64)
        labels, it = compact_territories(inp.points, m, labels, load + 1, allowed_arg,
                                         rc.compact_iters, A)
        meta["compact_iters"] = it
    best_labels, best_times, history, moves = rebalance_times(
        inp, cfg, voxel, method, rebalance, cost, m, allowed, A, labels)
    meta["boundary_moves"] = moves
    meta["makespan_history_s"] = history
    name = {"ot": "omt-eq10", "compact": "omt-eq10+compact"}[method]
    if rebalance > 0:
        name += "+rebalance"
    return Allocation(labels=best_labels, method=name, times_s=best_times, meta=meta)


@dataclass
class AssignResult:
    n_drones: int
    n_viewpoints: int
    method: str
    makespan_s: float
    counts: dict


def run(ws: Workspace, cfg: SkyplanConfig) -> AssignResult:
    """Read ``viewpoints.json``, write ``assignment.json`` for ``routing.drones`` drones."""
    started = time.time()
    specs = resolve_fleet(cfg, cfg.routing.drones)
    vs: ViewpointSet = ws.load_viewpoints()
    if not vs.viewpoints:
        raise InputError("no viewpoints to assign", str(ws.viewpoints),
                         "rerun `skyplan viewpoints`")
    voxel = cfg.planning.occupancy_voxel_m
    pts = vs.positions
    ids = vs.ids
    speed = float(np.mean([s.speed_mps for s in specs]))
    inp = AllocationInput(points=pts, yaw=np.array([v.yaw_deg for v in vs.viewpoints]),
                          pitch=np.array([v.pitch_deg for v in vs.viewpoints]),
                          mass_s=viewpoint_masses(pts, cfg, speed), specs=specs)
    alloc = allocate(inp, cfg, voxel, ids)
    out = []
    for u, s in enumerate(specs):
        idx = np.nonzero(alloc.labels == u)[0]
        dist = float(np.linalg.norm(pts[idx] - s.airport, axis=1).sum())
        endu = (s.nominal_s - s.current_s) * cfg.routing.endurance_scale
        out.append(DroneAssignment(id=s.id, viewpoint_ids=[int(ids[i]) for i in idx],
                                   mass_s=[float(x) for x in inp.mass_s[idx]],
                                   expected_time_s=float(alloc.times_s[u]),
                                   cost={"distance_m": dist, "endurance_term": endu,
                                         "total": dist + endu}))
    total_work = float(inp.mass_s.sum())
    meta = {k: v for k, v in alloc.meta.items() if k != "ot_wall_s"}  # wall time: manifest
    meta.update({"drones_requested": len(specs), "fleet": [s.as_dict() for s in specs],
                 "viewpoints": len(ids), "total_work_s": round(total_work, 2),
                 "makespan_estimate_s": round(float(alloc.times_s.max()), 2)})
    write_assignment(ws.assignment, Assignment(drones=out, method=alloc.method, meta=meta))
    record(ws, "assign", cfg, started, extra={"ot_wall_s": alloc.meta.get("ot_wall_s")})
    return AssignResult(n_drones=len(specs), n_viewpoints=len(ids), method=alloc.method,
                        makespan_s=float(alloc.times_s.max()),
                        counts={d.id: len(d.viewpoint_ids) for d in out})
