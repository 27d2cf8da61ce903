"""Tours, collision-free legs, sorties and `skyplan route`."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from skyplan.formats.routes import Assignment, DroneAssignment, write_assignment
from skyplan.formats.viewpoints import write_viewpoints
from skyplan.formats.voxels import write_voxel_map
from skyplan.geometry.flight import resolve_fleet
from skyplan.geometry.safety import check_routes
from skyplan.geometry.tsp import cycle_cost, split_sorties, tour_coords, tour_matrix
from skyplan.steps.route import DroneTask, plan_routes
from skyplan.workspace import Workspace
from tests.routing_scenes import box_map, config, viewpoint_set
from tests.util import run_cli


def _held_karp(C: np.ndarray) -> float:
    n = len(C)
    dp = {(1 << 0 | 1 << j, j): C[0, j] for j in range(1, n)}
    for size in range(3, n + 1):
        for sub in itertools.combinations(range(1, n), size - 1):
            mask = 1 | sum(1 << k for k in sub)
            for j in sub:
                prev = mask ^ (1 << j)
                dp[(mask, j)] = min(dp[(prev, k)] + C[k, j] for k in sub if k != j)
    full = (1 << n) - 1
    return min(dp[(full, j)] + C[j, 0] for j in range(1, n))


def test_tours_with_known_optima():
    # points on a circle: the optimum is the polygon
    n = 60
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rng = np.random.default_rng(1)
    perm = rng.permutation(n)
    pts = np.stack([30 * np.cos(t), 30 * np.sin(t), 10 + 0 * t], 1)[perm]
    order = tour_coords(pts)
    C = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert sorted(order.tolist()) == list(range(n))
    assert cycle_cost(order, C) == pytest.approx(n * 2 * 30 * np.sin(np.pi / n), rel=1e-6)
    # 8 x 8 grid with spacing 2: optimum 64 * 2
    g = np.stack(np.meshgrid(np.arange(8), np.arange(8), indexing="ij"), -1).reshape(-1, 2) * 2.0
    g = np.column_stack([g, np.full(64, 5.0)])[rng.permutation(64)]
    Cg = np.linalg.norm(g[:, None] - g[None], axis=2)
    assert cycle_cost(tour_matrix(Cg), Cg) == pytest.approx(128.0, rel=1e-9)
    # random small instances against an exact Held-Karp DP (matrix and coordinates engines)
    for seed in range(3):
        p = np.random.default_rng(seed).random((11, 3)) * 50
        Cr = np.linalg.norm(p[:, None] - p[None], axis=2)
        opt = _held_karp(Cr)
        assert cycle_cost(tour_matrix(Cr), Cr) == pytest.approx(opt, rel=1e-6)
        assert cycle_cost(tour_coords(p), Cr) == pytest.approx(opt, rel=1e-4)


def test_split_is_optimal_for_the_order():
    rng = np.random.default_rng(3)
    n = 9
    to_dep = rng.uniform(20, 60, n)
    step = rng.uniform(5, 30, n - 1)
    serv = np.full(n, 2.0)
    fixed, B0, B, swap = 10.0, 120.0, 160.0, 30.0
    sp = split_sorties(to_dep, step, serv, fixed, B0, B, swap)

    def time_of(i, j):
        return fixed + to_dep[i] + step[i:j].sum() + serv[i:j + 1].sum() + to_dep[j]

    best = np.inf
    for cuts in itertools.product([0, 1], repeat=n - 1):
        bounds = [0] + [k + 1 for k in range(n - 1) if cuts[k]] + [n]
        rs = [(bounds[q], bounds[q + 1] - 1) for q in range(len(bounds) - 1)]
        ts = [time_of(i, j) for i, j in rs]
        for initial in (False, True):
            budgets = [B if initial else B0] + [B] * (len(rs) - 1)
            if all(t <= b + 1e-9 for t, b in zip(ts, budgets, strict=True)):
                best = min(best, sum(ts) + swap * (len(rs) - 1 + initial))
    assert sp.total_s == pytest.approx(best)
    assert all(t <= B + 1e-9 for t in sp.times)


def _dist_to_box(p: np.ndarray, lo, hi) -> np.ndarray:
    d = np.maximum(np.maximum(np.asarray(lo) - p, 0), p - np.asarray(hi))
    return np.linalg.norm(np.maximum(d, 0), axis=-1)


def test_wall_forces_safe_detour():
    voxel = 0.5
    wall = ((-0.5, -10.0, 0.0), (0.5, 10.0, 12.0))
    vm = box_map(voxel=voxel, boxes=[wall])
    cfg = config(fleet=[{"id": "A", "airport": (-10.0, -15.0, 0.0)}])
    spec = resolve_fleet(cfg)[0]
    pts = np.array([[-4.0, 0, 5], [4.0, 0, 5], [-4, 4, 5], [4, 4, 5]])
    task = DroneTask(spec=spec, points=pts, yaw=np.zeros(4), pitch=np.zeros(4), ids=[0, 1, 2, 3])
    routes = plan_routes([task], vm, cfg)
    assert check_routes(routes, vm, cfg, [0, 1, 2, 3]) == []
    wps = [w for s in routes.drones[0].sorties for w in s.waypoints]
    vids = [w.viewpoint_id for w in wps if w.viewpoint_id is not None]
    assert sorted(vids) == [0, 1, 2, 3]
    P = np.array([w.position for s in routes.drones[0].sorties for w in s.waypoints])
    # the wall's occupied voxels fill this box (voxel cubes around the occupied centres)
    lo = np.array(wall[0]) - voxel / 2
    hi = np.array(wall[1]) + voxel / 2
    n_transit_between = 0
    for s in routes.drones[0].sorties:
        Q = np.array([w.position for w in s.waypoints])
        for a, b in zip(Q[:-1], Q[1:], strict=True):
            if np.allclose(a[:2], b[:2]) and np.allclose(a[:2], s.waypoints[0].position[:2]):
                continue  # take-off column
            t = np.linspace(0, 1, 2000)[:, None]
            d = _dist_to_box(a + t * (b - a), lo, hi)
            assert d.min() >= cfg.drone.safety_distance_m - 1e-6
            if a[0] * b[0] < 0:
                n_transit_between += 1
    assert n_transit_between >= 1  # it crossed from one side to the other, around the wall
    transit = [w for w in wps if w.viewpoint_id is None]
    assert len(transit) > 4  # airport/column points plus corners around the wall
    assert all(w.viewpoint_id is None for w in transit)
    # going around is longer than straight through
    assert routes.drones[0].length_m > 2 * np.linalg.norm(pts[0] - spec.airport)
    assert np.isfinite(P).all()
    # stopping the lazy loop after one round still flies only checked legs
    cfg1 = config(fleet=[{"id": "A", "airport": (-10.0, -15.0, 0.0)}], routing={"lazy_iters": 1})
    assert check_routes(plan_routes([task], vm, cfg1), vm, cfg1, [0, 1, 2, 3]) == []


def test_long_tour_splits_into_sorties():
    vm = box_map()
    cfg = config(fleet=[{"id": "A", "airport": (0.0, -18.0, 0.0)}],
                 drone={"endurance_s": 150.0, "reserve_frac": 0.2, "speed_mps": 4.0})
    spec = resolve_fleet(cfg)[0]
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-15, 15, 40), rng.uniform(-15, 15, 40),
                           rng.uniform(3, 10, 40)])
    task = DroneTask(spec=spec, points=pts, yaw=rng.uniform(0, 360, 40),
                     pitch=rng.uniform(-60, 0, 40), ids=list(range(100, 140)))
    routes = plan_routes([task], vm, cfg)
    d = routes.drones[0]
    assert len(d.sorties) >= 2 and d.duration_s > spec.budget_full_s
    for s in d.sorties:
        assert s.duration_s <= spec.budget_full_s + 1e-6
        assert np.allclose(s.waypoints[0].position, spec.airport)
        assert np.allclose(s.waypoints[-1].position, spec.airport)
    vids = [w.viewpoint_id for s in d.sorties for w in s.waypoints if w.viewpoint_id is not None]
    assert sorted(vids) == list(range(100, 140))
    assert check_routes(routes, vm, cfg, list(range(100, 140))) == []
    assert routes.makespan_s == pytest.approx(d.duration_s + cfg.routing.battery_swap_s *
                                              (len(d.sorties) - 1 + d.initial_swap))


def _workspace(tmp_path, vm, vs, cfg, asg=None):
    ws = Workspace(tmp_path / "ws")
    ws.root.mkdir(parents=True, exist_ok=True)
    ws.save_config(cfg)
    write_voxel_map(ws.occupancy, vm)
    write_viewpoints(ws.viewpoints, vs)
    if asg is not None:
        write_assignment(ws.assignment, asg)
    return ws


def _asg(groups: dict[str, list[int]]) -> Assignment:
    return Assignment(drones=[DroneAssignment(id=k, viewpoint_ids=v, mass_s=[1.0] * len(v),
                                              expected_time_s=0.0) for k, v in groups.items()],
                      method="test")


def test_route_cli_and_bad_input(tmp_path):
    vm = box_map(boxes=[((-2.0, -2.0, 0.0), (2.0, 2.0, 6.0))])
    fleet = [{"id": "A", "airport": (-12.0, -12.0, 0.0)},
             {"id": "B", "airport": (12.0, 12.0, 0.0), "speed_mps": 8.0, "endurance_s": 2000.0}]
    cfg = config(fleet=fleet)  # heterogeneous: B is faster and not fully charged
    ring = [[6 * np.cos(a), 6 * np.sin(a), 4.0] for a in np.linspace(0, 2 * np.pi, 12,
                                                                      endpoint=False)]
    vs = viewpoint_set(ring)
    ws = _workspace(tmp_path, vm, vs, cfg)
    assert run_cli("assign", ws.root, check=True).returncode == 0
    assert run_cli("route", ws.root, check=True).returncode == 0
    rep = json.loads(ws.validation.read_text())
    assert rep["ok"] and rep["violations"] == []
    import hashlib
    assert rep["routes_sha256"] == hashlib.sha256(ws.routes.read_bytes()).hexdigest()
    assert run_cli("validate", ws.root).returncode == 0
    data = json.loads(ws.routes.read_text())
    assert {d["id"] for d in data["drones"]} == {"A", "B"}
    assert data["makespan_s"] > 0
    b = next(d for d in data["drones"] if d["id"] == "B")
    s0 = b["sorties"][0]
    L = sum(np.linalg.norm(np.subtract(q["position"], p["position"]))
            for p, q in zip(s0["waypoints"][:-1], s0["waypoints"][1:], strict=True))
    n_ph = sum(w["viewpoint_id"] is not None for w in s0["waypoints"])
    # B's own speed; no turning (all viewpoints share heading and pitch)
    assert s0["duration_s"] == pytest.approx(cfg.drone.takeoff_landing_s + L / 8.0 +
                                             n_ph * cfg.drone.capture_s, abs=0.02)

    def fails(tmp, vm_, vs_, cfg_, asg, text):
        w = _workspace(tmp, vm_, vs_, cfg_, asg)
        r = run_cli("route", w.root)
        assert r.returncode != 0, r.stdout
        assert len(r.stderr.strip().splitlines()) == 1 and text in r.stderr, r.stderr
        assert not w.routes.exists()

    ids = list(range(12))
    # a viewpoint inside the obstacle
    bad = viewpoint_set(ring + [[0.0, 0.0, 3.0]])
    fails(tmp_path / "in", vm, bad, cfg, _asg({"A": ids + [12], "B": []}), "viewpoint 12")
    # unreachable: a free pocket sealed inside a hollow box
    shell = [((5.0, -16.0, 0.0), (11.0, -10.0, 8.0))]
    vm2 = box_map(boxes=shell)
    vm2.state[(np.abs(vm2.centers(np.argwhere(np.ones(vm2.shape, bool))) -
                      [8.0, -13.0, 4.0]).max(axis=1) <= 1.5).reshape(vm2.shape)] = 1
    from skyplan.formats.voxels import esdf_from_state
    vm2.esdf = esdf_from_state(vm2.state, vm2.voxel_size)
    vm2.state.setflags(write=False)
    bad2 = viewpoint_set(ring + [[8.0, -13.0, 4.0]])
    cfg2 = config(fleet=fleet, drone={"safety_distance_m": 0.5})
    fails(tmp_path / "sealed", vm2, bad2, cfg2, _asg({"A": ids + [12], "B": []}), "unreachable")
    # airport inside an obstacle
    cfg3 = config(fleet=[{"id": "A", "airport": (0.0, 0.0, 0.0)}, fleet[1]])
    fails(tmp_path / "ap", vm, vs, cfg3, _asg({"A": ids[:6], "B": ids[6:]}), "airport of drone A")
    # inconsistent ids
    fails(tmp_path / "ids", vm, vs, cfg, _asg({"A": ids[:6] + [99], "B": ids[6:]}),
          "viewpoint 99")
    fails(tmp_path / "miss", vm, vs, cfg, _asg({"A": ids[:5], "B": ids[6:]}), "viewpoint 5")
    # a viewpoint farther than a full battery allows out and back
    cfg4 = config(fleet=fleet, drone={"endurance_s": 100.0, "reserve_frac": 0.1})
    far = viewpoint_set(ring[:3] + [[19.0, -19.0, 4.0]])
    fails(tmp_path / "far", box_map(lo=(-20, -20, -1), hi=(20, 20, 16)), far, cfg4,
          _asg({"A": [0, 1, 2, 3], "B": []}), "viewpoint 3")


def test_large_share_uses_coordinates_engine_and_repairs_blocked_legs():
    vm = box_map(boxes=[((-0.5, -10.0, 0.0), (0.5, 10.0, 12.0))])
    cfg = config(fleet=[{"id": "A", "airport": (-10.0, -15.0, 0.0)}],
                 routing={"tsp_matrix_max": 5})
    spec = resolve_fleet(cfg)[0]
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.choice([-1, 1], 30) * rng.uniform(3, 8, 30),
                           rng.uniform(-8, 8, 30), rng.uniform(3, 10, 30)])
    task = DroneTask(spec=spec, points=pts, yaw=np.zeros(30), pitch=np.zeros(30),
                     ids=list(range(30)))
    routes = plan_routes([task], vm, cfg)
    assert routes.meta["blocked_edges"] >= 1
    assert check_routes(routes, vm, cfg, list(range(30))) == []


def test_morton_order_is_a_cheap_valid_tour():
    from skyplan.geometry.tsp import morton_order

    p = np.random.default_rng(0).random((500, 3)) * 100
    o = morton_order(p)
    assert sorted(o.tolist()) == list(range(500))
    C = np.linalg.norm(p[:, None] - p[None], axis=2)
    rand = cycle_cost(np.random.default_rng(1).permutation(500), C)
    assert cycle_cost(o, C) < 0.3 * rand  # far better than a random order


def test_airport_outside_the_scanned_grid_is_refused():
    from skyplan.errors import InputError

    vm = box_map()
    cfg = config(fleet=[{"id": "Z", "airport": (30.0, 0.0, 0.0)}])  # grid ends at x = 20
    task = DroneTask(spec=resolve_fleet(cfg)[0], points=np.array([[0.0, 0, 5]]), yaw=np.zeros(1),
                     pitch=np.zeros(1), ids=[7])
    with pytest.raises(InputError, match="airport of drone Z"):
        plan_routes([task], vm, cfg)
    st = vm.box_states(np.array([19.0, -1, 1]), np.array([25.0, 1, 2]))
    assert (st == 0).any()  # the part beyond the grid counts as unknown
