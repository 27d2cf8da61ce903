"""Benchmark of `skyplan assign` / `skyplan route` building blocks.

1. Tour quality and time at n ≈ 1000: skyplan's tour engine (LKH-3 via elkai with tuned
   parameters, coordinates and explicit-matrix inputs) against elkai's default LKH-3 call,
   OR-Tools routing (guided local search, 10 s) and known optima (points on a circle, a grid).
2. Allocation time for 100k viewpoints x 16 drones (eq. 10 transport by OR-Tools min-cost flow;
   POT's ot.emd on a smaller instance for comparison; compact-territory iterations).
3. Fleet makespan against the lower bound max(total work / N, longest single out-and-back)
   and against OR-Tools' own multi-vehicle VRP (min-makespan) on the same instance.

Run: ``python benchmarks/route.py [--quick]``; writes ``benchmarks/results/route.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skyplan.config import config_from_dict  # noqa: E402
from skyplan.geometry.flight import climb_height, resolve_fleet  # noqa: E402
from skyplan.geometry.transport import capacities, compact_territories, solve_transport  # noqa
from skyplan.geometry.tsp import cycle_cost, tour_coords, tour_matrix  # noqa: E402
from skyplan.steps.assign import AllocationInput, allocate, viewpoint_masses  # noqa: E402


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def ortools_tsp(C: np.ndarray, seconds: int) -> np.ndarray:
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = len(C)
    M = np.rint(C * 1000).astype(np.int64)
    man = pywrapcp.RoutingIndexManager(n, 1, 0)
    rt = pywrapcp.RoutingModel(man)
    Ml = M.tolist()
    cb = rt.RegisterTransitCallback(lambda i, j: Ml[man.IndexToNode(i)][man.IndexToNode(j)])
    rt.SetArcCostEvaluatorOfAllVehicles(cb)
    p = pywrapcp.DefaultRoutingSearchParameters()
    p.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    p.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    p.time_limit.seconds = seconds
    sol = rt.SolveWithParameters(p)
    idx, order = rt.Start(0), []
    while not rt.IsEnd(idx):
        order.append(man.IndexToNode(idx))
        idx = sol.Value(rt.NextVar(idx))
    return np.asarray(order)


def bench_tours(quick: bool) -> dict:
    import elkai

    rng = np.random.default_rng(0)
    n = 1000
    out = {}
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    circle = np.stack([200 * np.cos(t), 200 * np.sin(t), np.full(n, 30.0)], 1)[rng.permutation(n)]
    g = np.stack(np.meshgrid(np.arange(32), np.arange(32), indexing="ij"), -1).reshape(-1, 2)
    grid = np.column_stack([g * 5.0, np.full(len(g), 20.0)])[rng.permutation(len(g))]
    rand = np.column_stack([rng.uniform(0, 1000, n), rng.uniform(0, 1000, n),
                            rng.uniform(10, 60, n)])
    cases = {"circle_1000": (circle, n * 2 * 200 * np.sin(np.pi / n)),
             "grid_32x32": (grid, len(grid) * 5.0), "random3d_1000": (rand, None)}
    for name, (pts, opt) in cases.items():
        C = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        row = {"n": len(pts), "optimum": opt}
        t0 = time.perf_counter()
        o = tour_coords(pts)
        row["skyplan_coords"] = {"length": cycle_cost(o, C), "s": time.perf_counter() - t0}
        t0 = time.perf_counter()
        o = tour_matrix(C)
        row["skyplan_matrix"] = {"length": cycle_cost(o, C), "s": time.perf_counter() - t0}
        t0 = time.perf_counter()
        o = np.asarray(elkai.DistanceMatrix(np.rint(C * 1000).astype(int).tolist())
                       .solve_tsp(runs=1)[:-1])
        row["elkai_default"] = {"length": cycle_cost(o, C), "s": time.perf_counter() - t0}
        if not quick and name == "random3d_1000":
            t0 = time.perf_counter()
            o = ortools_tsp(C, 10)
            row["ortools_gls_10s"] = {"length": cycle_cost(o, C), "s": time.perf_counter() - t0}
        ref = opt if opt is not None else row["elkai_default"]["length"]
        for k in [k for k in row if isinstance(row[k], dict)]:
            row[k]["gap_vs_ref_pct"] = 100.0 * (row[k]["length"] / ref - 1.0)
        row["reference"] = "optimum" if opt is not None else "elkai_default"
        out[name] = row
        print(name, {k: (round(v["length"], 2), round(v["s"], 2),
                         round(v["gap_vs_ref_pct"], 3)) for k, v in row.items()
                     if isinstance(v, dict)}, flush=True)
    return out


def bench_assign(quick: bool) -> dict:
    import ot

    rng = np.random.default_rng(1)
    V, U = (20000 if quick else 100000), 16
    pts = np.column_stack([rng.uniform(0, 400, V), rng.uniform(0, 400, V), rng.uniform(5, 60, V)])
    air = np.column_stack([rng.uniform(0, 400, U), rng.uniform(0, 400, U), np.zeros(U)])
    e = rng.uniform(1500, 3000, U)
    cfg = config_from_dict({})
    t0 = time.perf_counter()
    mass = viewpoint_masses(pts, cfg, cfg.drone.speed_mps)
    m = np.maximum(1, np.rint(mass / 0.1)).astype(np.int64)
    D = np.linalg.norm(pts[None] - air[:, None], axis=2)
    cost = D + ((3000 - e) * cfg.routing.endurance_scale)[:, None]
    cap = capacities(m, e, cfg.routing.capacity_slack)
    t1 = time.perf_counter()
    res = solve_transport(cost, cap, m)
    t2 = time.perf_counter()
    load = np.bincount(res.labels, weights=m, minlength=U).astype(np.int64)
    lab, it = compact_territories(pts, m, res.labels, load + 1, None, cfg.routing.compact_iters,
                                  air)
    t3 = time.perf_counter()
    row = {"viewpoints": V, "drones": U, "prepare_s": t1 - t0, "ot_mincostflow_s": t2 - t1,
           "ot_objective": res.objective, "n_split": res.n_split,
           "compact_iters": it, "compact_s": t3 - t2, "peak_rss_mb": peak_mb()}
    # POT network simplex on a 20k subset (same formulation with a dummy sink)
    k = 20000
    sub = slice(0, k)
    capk = capacities(m[sub], e, cfg.routing.capacity_slack)
    t0 = time.perf_counter()
    r_mcf = solve_transport(cost[:, sub], capk, m[sub])
    t_mcf = time.perf_counter() - t0
    Ce = np.concatenate([np.rint(cost[:, sub] * 100), np.zeros((U, 1))], 1)
    b = np.concatenate([m[sub], [capk.sum() - m[sub].sum()]]).astype(float)
    t0 = time.perf_counter()
    G = ot.emd(capk.astype(float), b, Ce, numItermax=50_000_000)
    t_emd = time.perf_counter() - t0
    row["subset_20k"] = {"mincostflow_s": t_mcf, "pot_emd_s": t_emd,
                         "mincostflow_objective_int": float(
                             (r_mcf.flows * np.rint(cost[:, sub] * 100)).sum()),
                         "pot_emd_objective_int": float((G * Ce).sum())}
    print("assign", json.dumps(row, default=float), flush=True)
    return row


def vrp_makespan(pts, yaw, pitch, specs, cfg, tops, seconds) -> float:
    """OR-Tools multi-depot VRP minimising the longest drone time (no sortie split)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    from skyplan.geometry.flight import turn_time

    U = len(specs)
    nodes = np.vstack([tops, pts])
    N = len(nodes)
    D = np.linalg.norm(nodes[:, None] - nodes[None], axis=2)
    T = np.zeros((U, N, N))
    rot = np.zeros((N, N))
    rot[U:, U:] = turn_time(yaw[:, None], pitch[:, None], yaw[None], pitch[None], cfg.drone)
    for u, s in enumerate(specs):
        T[u] = D / s.speed_mps + rot
        T[u][U:, :] += cfg.drone.capture_s  # service time when leaving a viewpoint
    Ti = np.rint(T * 100).astype(np.int64)
    man = pywrapcp.RoutingIndexManager(N, U, list(range(U)), list(range(U)))
    rt = pywrapcp.RoutingModel(man)
    cbs = []
    for u in range(U):
        M = Ti[u].tolist()
        cbs.append(rt.RegisterTransitCallback(
            lambda i, j, M=M: M[man.IndexToNode(i)][man.IndexToNode(j)]))
        rt.SetArcCostEvaluatorOfVehicle(cbs[-1], u)
    rt.AddDimensionWithVehicleTransits(cbs, 0, 10**9, True, "time")
    rt.GetDimensionOrDie("time").SetGlobalSpanCostCoefficient(100)
    p = pywrapcp.DefaultRoutingSearchParameters()
    p.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    p.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    p.time_limit.seconds = seconds
    sol = rt.SolveWithParameters(p)
    worst = 0.0
    for u, s in enumerate(specs):
        idx, t = rt.Start(u), 0.0
        col = (tops[u][2] - s.airport[2]) * 2 / s.speed_mps
        while not rt.IsEnd(idx):
            nxt = sol.Value(rt.NextVar(idx))
            t += T[u][man.IndexToNode(idx), man.IndexToNode(nxt)]
            idx = nxt
        worst = max(worst, t + col + cfg.drone.takeoff_landing_s)
    return worst


def bench_makespan(quick: bool) -> dict:
    out = {}
    rng = np.random.default_rng(2)
    n = 300 if quick else 400
    a = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(20, 40, n)
    pts = np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(5, 40, n)])
    yaw = rng.uniform(0, 360, n)
    pitch = rng.uniform(-60, 0, n)
    fleet = [{"id": k, "airport": (x, y, 0.0)} for k, (x, y) in
             zip("ABCD", [(-60, -60), (60, -60), (60, 60), (-60, 60)], strict=True)]
    for label, drone in (("single_sortie", {"endurance_s": 20000.0}),
                         ("with_sorties", {"endurance_s": 600.0})):
        cfg = config_from_dict({"fleet": {"drones": fleet}, "drone": drone})
        specs = resolve_fleet(cfg)
        inp = AllocationInput(points=pts, yaw=yaw, pitch=pitch,
                              mass_s=viewpoint_masses(pts, cfg, cfg.drone.speed_mps),
                              specs=specs)
        row = {}
        for name, method, reb in (("ot_eq10", "ot", 0), ("compact", "compact", 0),
                                  ("compact_rebalanced", "compact", None)):
            t0 = time.perf_counter()
            al = allocate(inp, cfg, 0.25, method=method, rebalance=reb)
            row[name] = {"makespan_s": float(al.times_s.max()), "s": time.perf_counter() - t0,
                         "times_s": [round(float(x), 1) for x in al.times_s]}
        tops = np.stack([s.airport + [0, 0, climb_height(s.airport, cfg, 0.25)] for s in specs])
        work = float(inp.mass_s.sum())
        ob = max(float(np.min([cfg.drone.takeoff_landing_s + 2 * (np.linalg.norm(p - tops[u])
                                + tops[u][2]) / specs[u].speed_mps + cfg.drone.capture_s
                               for u in range(len(specs))])) for p in pts)
        row["lower_bound_s"] = max(work / len(specs), ob)
        row["lower_bound_parts"] = {"work_per_drone_s": work / len(specs), "longest_single_s": ob}
        if label == "single_sortie" and not quick:
            t0 = time.perf_counter()
            row["ortools_vrp_30s"] = {"makespan_s": vrp_makespan(pts, yaw, pitch, specs, cfg,
                                                                 tops, 30),
                                      "s": time.perf_counter() - t0}
        for v in row.values():
            if isinstance(v, dict) and "makespan_s" in v:
                v["vs_lower_bound"] = v["makespan_s"] / row["lower_bound_s"]
        out[label] = row
        print("makespan", label, json.dumps(row, default=float), flush=True)
    return out


def bench_route_step(quick: bool) -> dict:
    """Collision-free routes on a courtyard building map (70 x 70 x 26 m at 0.25 m voxels)."""
    import skyplan.geometry.paths as paths
    from skyplan.geometry.safety import check_routes
    from skyplan.steps.route import DroneTask, plan_routes
    from tests.routing_scenes import box_map, config

    calls = []
    orig = paths.dijkstra

    def timed(*a, **k):
        t = time.perf_counter()
        r = orig(*a, **k)
        calls.append(time.perf_counter() - t)
        return r

    paths.dijkstra = timed
    walls = [((-20, -20, 0), (20, -12, 15)), ((-20, 12, 0), (20, 20, 15)),
             ((-20, -20, 0), (-12, 20, 15)), ((12, -20, 0), (20, 0, 15))]
    t0 = time.perf_counter()
    vm = box_map(lo=(-35, -35, -1), hi=(35, 35, 25), voxel=0.25, boxes=walls)
    t_map = time.perf_counter() - t0
    cfg = config(fleet=[{"id": "A", "airport": (-30, -30, 0)}, {"id": "B", "airport": (30, 30, 0)}],
                 planning={"occupancy_voxel_m": 0.25}, drone={"safety_distance_m": 1.5})
    specs = resolve_fleet(cfg)
    rng = np.random.default_rng(0)
    pts = []
    for z in (3, 7, 11):
        for x in np.linspace(-22, 22, 23):
            pts += [[x, -22.5, z], [x, 22.5, z]]
        for y in np.linspace(-10, 10, 11):
            pts += [[-9.5, y, z], [9.5, y, z]]
    pts = np.array(pts, float)
    lab = (pts[:, 0] > 0).astype(int)
    tasks = []
    for u in range(2):
        k = int((lab == u).sum())
        tasks.append(DroneTask(spec=specs[u], points=pts[lab == u], yaw=rng.uniform(0, 360, k),
                               pitch=np.zeros(k), ids=np.nonzero(lab == u)[0].tolist()))
    t0 = time.perf_counter()
    routes = plan_routes(tasks, vm, cfg)
    t_plan = time.perf_counter() - t0
    t0 = time.perf_counter()
    viol = check_routes(routes, vm, cfg, list(range(len(pts))))
    t_val = time.perf_counter() - t0
    paths.dijkstra = orig
    row = {"voxels": int(np.prod(vm.shape)), "viewpoints": len(pts), "map_s": t_map,
           "plan_s": t_plan, "dijkstra_calls": len(calls), "dijkstra_s": float(sum(calls)),
           "blocked_edges": routes.meta["blocked_edges"], "validate_s": t_val,
           "violations": len(viol), "makespan_s": routes.makespan_s}
    print("route_step", json.dumps(row, default=float), flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller instances, no OR-Tools runs")
    ap.add_argument("--parts", default="tours,assign,makespan,route_step",
                    help="comma-separated subset; others are kept from the previous results")
    args = ap.parse_args()
    t0 = time.time()
    out = Path(__file__).resolve().parent / "results" / "route.json"
    res = json.loads(out.read_text()) if out.exists() else {}
    res.update({"machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
                "python": platform.python_version(), "quick": args.quick})
    parts = args.parts.split(",")
    for name, fn in (("tours", bench_tours), ("assign", bench_assign),
                     ("makespan", bench_makespan), ("route_step", bench_route_step)):
        if name in parts:
            res[name] = fn(args.quick)
    res["wall_s"] = time.time() - t0
    res["peak_rss_mb"] = peak_mb()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=float) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
