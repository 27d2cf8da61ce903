"""Allocation by optimal mass transport and `skyplan assign`."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy.optimize import linprog

from skyplan.formats.routes import read_assignment
from skyplan.formats.viewpoints import write_viewpoints
from skyplan.geometry.flight import resolve_fleet
from skyplan.geometry.transport import capacities, solve_transport
from skyplan.steps.assign import AllocationInput, allocate, viewpoint_masses
from skyplan.workspace import Workspace
from tests.routing_scenes import config, viewpoint_set
from tests.util import run_cli


def _lp(cost, supply, demand):
    U, V = cost.shape
    A_ub = np.zeros((U, U * V))
    for u in range(U):
        A_ub[u, u * V:(u + 1) * V] = 1
    A_eq = np.zeros((V, U * V))
    for v in range(V):
        A_eq[v, v::V] = 1
    r = linprog(cost.ravel(), A_ub=A_ub, b_ub=supply, A_eq=A_eq, b_eq=demand, method="highs")
    return r.fun


def test_transport_exact_against_lp_and_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(5):
        U, V = 3, 15
        cost = rng.uniform(0, 50, (U, V))
        demand = rng.integers(1, 20, V)
        supply = capacities(demand, rng.uniform(0.5, 1.5, U), 0.2)
        res = solve_transport(cost, supply, demand)
        assert (res.flows.sum(axis=0) == demand).all()
        assert (res.flows.sum(axis=1) <= supply).all()
        # integer-scaled costs (0.01 resolution): the LP optimum within rounding
        assert res.objective == pytest.approx(_lp(cost, supply, demand),
                                              abs=0.005 * demand.sum())
    # unit masses: the transport optimum is the best capacity-feasible assignment
    for seed in range(3):
        r = np.random.default_rng(seed)
        cost = r.uniform(0, 10, (3, 7))
        cap = np.array([3, 2, 2])
        best = min(sum(cost[a[v], v] for v in range(7))
                   for a in itertools.product(range(3), repeat=7)
                   if all(a.count(u) <= cap[u] for u in range(3)))
        res = solve_transport(cost, cap, np.ones(7, int))
        assert sum(cost[res.labels[v], v] for v in range(7)) == pytest.approx(best, abs=0.02)


def _ring(n=160, r=15.0, seed=0):
    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0, 2 * np.pi, n))
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(3, 12, n)], 1)


def _inp(pts, cfg, n=None):
    specs = resolve_fleet(cfg, n)
    return AllocationInput(points=pts, yaw=np.zeros(len(pts)), pitch=np.zeros(len(pts)),
                           mass_s=viewpoint_masses(pts, cfg, cfg.drone.speed_mps), specs=specs)


def test_capacities_respected_and_low_endurance_gets_less():
    pts = _ring()
    fleet = [{"id": "A", "airport": (-20.0, 0.0, 0.0)},
             {"id": "B", "airport": (20.0, 0.0, 0.0), "endurance_s": 1200.0}]
    cfg = config(fleet=fleet, routing={"capacity_slack": 0.1})
    inp = _inp(pts, cfg)
    al = allocate(inp, cfg, method="ot", rebalance=0)
    m = np.maximum(1, np.rint(inp.mass_s / 0.1)).astype(int)
    cap = capacities(m, [3000.0, 1200.0], 0.1)
    load = np.bincount(al.labels, weights=m, minlength=2)
    assert (load <= cap + m.max()).all()  # a split viewpoint adds at most its own mass
    assert load[1] < 0.5 * load[0]
    assert (al.labels == 1).sum() < (al.labels == 0).sum()
    # eq. 10's endurance term with slack: the drone with less charge serves no more than it must
    assert load[1] <= cap[1] + m.max()


def test_equal_drones_small_makespan_spread_and_compact_shares():
    pts = _ring(200)
    fleet = [{"id": k, "airport": (x, y, 0.0)} for k, (x, y) in
             zip("ABCD", [(-18, -18), (18, -18), (18, 18), (-18, 18)], strict=True)]
    cfg = config(fleet=fleet, drone={"endurance_s": 600.0})
    inp = _inp(pts, cfg)
    al = allocate(inp, cfg)
    t = al.times_s
    assert (t > 0).all()
    assert (t.max() - t.min()) / t.max() < 0.15
    assert al.times_s.max() <= al.meta["makespan_history_s"][0] + 1e-6
    # compact: each share is a contiguous arc of the ring (few label changes around it)
    changes = int((al.labels != np.roll(al.labels, 1)).sum())
    assert changes <= 8


def test_faster_drone_gets_more_work_after_rebalancing():
    pts = _ring(160)
    fleet = [{"id": "A", "airport": (-18.0, 0.0, 0.0), "speed_mps": 2.0},
             {"id": "B", "airport": (18.0, 0.0, 0.0), "speed_mps": 8.0}]
    cfg = config(fleet=fleet, routing={"rebalance_iters": 4})
    inp = _inp(pts, cfg)
    before = allocate(inp, cfg, rebalance=0)
    after = allocate(inp, cfg)
    assert after.times_s.max() < before.times_s.max()
    assert (after.labels == 1).sum() > (before.labels == 1).sum()


def test_assign_cli_clones_and_bad_input(tmp_path):
    ws = Workspace(tmp_path / "ws")
    assert run_cli("init", ws.root, check=True).returncode == 0
    cfg = config(fleet=[{"id": "A", "airport": (-20.0, 0.0, 0.0)},
                        {"id": "B", "airport": (20.0, 0.0, 0.0)}])
    ws.save_config(cfg)
    write_viewpoints(ws.viewpoints, viewpoint_set(_ring(60), ids=list(range(10, 70))))
    assert run_cli("assign", ws.root, "--drones", "3", check=True).returncode == 0
    asg = read_assignment(ws.assignment)
    assert [d.id for d in asg.drones] == ["A", "B", "A-2"]
    ids = sorted(i for d in asg.drones for i in d.viewpoint_ids)
    assert ids == list(range(10, 70))
    data = json.loads(ws.assignment.read_text())
    assert data["meta"]["fleet"][2]["airport"] == [-20.0, 0.0, 0.0]
    assert all(set(d["cost"]) == {"distance_m", "endurance_term", "total"} for d in data["drones"])
    before = ws.assignment.read_bytes()

    def fails(args, text, cfg_=None):
        if cfg_ is not None:
            ws.save_config(cfg_)
        r = run_cli("assign", ws.root, *args)
        assert r.returncode != 0 and text in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        assert ws.assignment.read_bytes() == before  # nothing written

    fails(["--drones", "0"], "--drones 0")
    fails([], "drone B", config(fleet=[{"id": "A", "airport": (-20.0, 0.0, 0.0)},
                                       {"id": "B", "airport": (20.0, 0.0, 0.0),
                                        "endurance_s": 300.0}]))
    ws.save_config(cfg)
    write_viewpoints(ws.viewpoints, viewpoint_set(np.vstack([_ring(10), [[3000.0, 0, 10]]]),
                                                  ids=list(range(11))))
    fails([], "viewpoint 10", config(fleet=[{"id": "A", "airport": (-20.0, 0.0, 0.0)}],
                                     drone={"endurance_s": 900.0}))
