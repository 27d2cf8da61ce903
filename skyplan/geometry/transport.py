"""Exact discrete optimal transport (drones -> viewpoints) by min-cost flow, and the
compact-territory variant (capacity-constrained clustering iterated with transport).

Sources are drones with an integer capacity, sinks are viewpoints with an integer mass;
capacity beyond the total mass drains into a zero-cost dummy sink, so the problem is the
(possibly unbalanced) transport LP, solved exactly by OR-Tools' network simplex-class
min-cost flow on integer-scaled costs. A basic optimal solution splits at most U−1 viewpoints
between two drones; each goes to the drone carrying most of its mass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ortools.graph.python import min_cost_flow

from skyplan.errors import InfeasibleError

COST_SCALE = 100.0  # integer cost units per cost unit (cm when costs are metres)


@dataclass
class TransportResult:
    labels: np.ndarray  # (V,) drone index per viewpoint
    flows: np.ndarray  # (U, V) int64 mass units moved
    objective: float  # sum(flow * cost) in cost units x mass units
    n_split: int  # viewpoints whose mass was split between drones


def solve_transport(cost: np.ndarray, supply: np.ndarray, demand: np.ndarray,
                    allowed: np.ndarray | None = None, scale: float | None = None
                    ) -> TransportResult:
    """Exact min-cost transport. ``cost`` (U, V) float, ``supply`` (U,) int, ``demand`` (V,)
    int with ``supply.sum() >= demand.sum()``; ``allowed`` (U, V) bool masks arcs out."""
    cost = np.asarray(cost, float)
    U, V = cost.shape
    supply = np.asarray(supply, np.int64)
    demand = np.asarray(demand, np.int64)
    if supply.sum() < demand.sum():
        raise InfeasibleError(f"drone capacity {supply.sum()} is below the work {demand.sum()}",
                              "assign", "raise capacity_slack or add drones")
    if allowed is None:
        tails, heads = np.divmod(np.arange(U * V, dtype=np.int64), V)
    else:
        tails, heads = np.nonzero(allowed)
        tails = tails.astype(np.int64)
        heads = heads.astype(np.int64)
    c = cost[tails, heads]
    if scale is None:  # keep integer costs well inside int64 with the total flow
        top = max(float(np.abs(c).max(initial=0.0)), 1e-9)
        scale = min(COST_SCALE, 2e9 / top)
    icost = np.rint(c * scale).astype(np.int64)
    smcf = min_cost_flow.SimpleMinCostFlow()
    smcf.add_arcs_with_capacity_and_unit_cost(tails, heads + U, demand[heads], icost)
    excess = int(supply.sum() - demand.sum())
    dummy = U + V
    if excess > 0:
        smcf.add_arcs_with_capacity_and_unit_cost(
            np.arange(U, dtype=np.int64), np.full(U, dummy, np.int64), supply,
            np.zeros(U, np.int64))
    supplies = np.concatenate([supply, -demand, [-excess]]).astype(np.int64)
    smcf.set_nodes_supplies(np.arange(U + V + 1, dtype=np.int64), supplies)
    status = smcf.solve()
    if status != smcf.OPTIMAL:
        raise InfeasibleError("no allocation satisfies the drone capacities and battery reach",
                              "assign", "raise routing.capacity_slack, add drones or closer "
                              "airports")
    f = smcf.flows(np.arange(len(tails), dtype=np.int64))
    flows = np.zeros((U, V), np.int64)
    flows[tails, heads] = f
    labels = np.argmax(flows, axis=0)
    n_split = int(((flows > 0).sum(axis=0) > 1).sum())
    objective = float((flows[tails, heads] * c).sum())
    return TransportResult(labels=labels, flows=flows, objective=objective, n_split=n_split)


def capacities(masses: np.ndarray, weights: np.ndarray, slack: float) -> np.ndarray:
    """Integer capacities proportional to ``weights`` with ``(1 + slack)`` head-room; they sum
    to at least the total mass."""
    w = np.asarray(weights, float)
    total = int(np.asarray(masses).sum())
    cap = np.ceil(total * (1.0 + slack) * w / w.sum()).astype(np.int64)
    return np.maximum(cap, 0)


def centroids(points: np.ndarray, masses: np.ndarray, labels: np.ndarray, n: int,
              fallback: np.ndarray) -> np.ndarray:
    """Mass-weighted centroid of each label's points (``fallback[u]`` when a label is empty)."""
    w = np.bincount(labels, weights=masses, minlength=n)
    c = np.stack([np.bincount(labels, weights=masses * points[:, k], minlength=n)
                  for k in range(3)], axis=1)
    out = np.array(fallback, float, copy=True)
    ok = w > 0
    out[ok] = c[ok] / w[ok, None]
    return out


def compact_territories(points: np.ndarray, masses: np.ndarray, labels: np.ndarray,
                        cap: np.ndarray, allowed: np.ndarray | None, iters: int,
                        fallback: np.ndarray, nearest: int = 6) -> tuple[np.ndarray, int]:
    """Capacity-constrained clustering: alternate centroids and exact transport on squared
    distance to the centroids (a capacity-constrained power diagram, so each share is a
    contiguous region). With many drones each viewpoint only gets arcs to its ``nearest``
    centroids and its current drone (all arcs again if that is infeasible). Returns the labels
    and the iterations done."""
    U = len(cap)
    V = len(labels)
    done = 0
    for _ in range(iters):
        c = centroids(points, masses, labels, U, fallback)
        d2 = ((points[None, :, :] - c[:, None, :]) ** 2).sum(axis=2)
        mask = allowed
        if U > nearest + 1:
            near = np.argpartition(d2, nearest, axis=0)[:nearest]
            mask = np.zeros((U, V), bool)
            mask[near, np.arange(V)[None, :]] = True
            mask[labels, np.arange(V)] = True
            if allowed is not None:
                mask &= allowed
        try:
            new = solve_transport(d2, cap, masses, mask).labels
        except InfeasibleError:
            new = solve_transport(d2, cap, masses, allowed).labels
        done += 1
        changed = int((new != labels).sum())
        labels = new
        if changed <= max(0, V // 1000):
            break
    return labels, done
