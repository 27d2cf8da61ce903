"""Tours: LKH-3 (through the ``elkai`` package) on 3D coordinates or an explicit cost
matrix, exact enumeration for tiny tours, and the optimal split of a giant tour into
battery sorties (route-first cluster-second, Beasley 1983: exact for the fixed order).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from elkai import _elkai

from skyplan.errors import InfeasibleError
from skyplan.geometry.jit import nb

BRUTE_MAX = 8  # tours of at most this many nodes are enumerated exactly


def _params(runs: int, max_trials: int, seed: int) -> str:
    return (f"RUNS = {runs}\nMAX_TRIALS = {max_trials}\nINITIAL_PERIOD = 100\n"
            f"SEED = {seed + 1}\nPROBLEM_FILE = :stdin:\n")


def _brute(cost: np.ndarray) -> np.ndarray:
    n = len(cost)
    best, best_c = None, np.inf
    for perm in itertools.permutations(range(1, n)):
        if n > 2 and perm[0] > perm[-1]:  # each cycle once (symmetric costs)
            continue
        order = (0, *perm)
        c = cost[list(order), list(order[1:]) + [0]].sum()
        if c < best_c:
            best, best_c = order, c
    return np.asarray(best, int)


def _rotate(order: list[int] | np.ndarray, start: int = 0) -> np.ndarray:
    order = np.asarray(order, int)
    k = int(np.nonzero(order == start)[0][0])
    return np.roll(order, -k)


def tour_matrix(cost: np.ndarray, runs: int = 1, max_trials: int = 100, seed: int = 0
                ) -> np.ndarray:
    """Cyclic tour (node order starting at node 0) minimising a symmetric cost matrix."""
    cost = np.asarray(cost, float)
    n = len(cost)
    if n <= BRUTE_MAX:
        return _brute(cost)
    top = max(float(cost.max()), 1e-9)
    imat = np.rint(cost * min(1000.0, 5e7 / top)).astype(np.int64)  # LKH needs integers
    text = (f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
            "EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n"
            + "\n".join(" ".join(map(str, row)) for row in imat.tolist()) + "\n")
    sol = _elkai.solve_problem(_params(runs, max_trials, seed), text)
    return _rotate(np.asarray(sol, int) - 1)


def tour_coords(points: np.ndarray, runs: int = 1, max_trials: int = 100, seed: int = 0
                ) -> np.ndarray:
    """Cyclic tour (starting at node 0) minimising Euclidean 3D length (LKH EUC_3D, mm units)."""
    p = np.asarray(points, float)
    n = len(p)
    if n <= BRUTE_MAX:
        return _brute(np.linalg.norm(p[:, None] - p[None], axis=2))
    q = (p - p.min(axis=0)) * 1000.0
    text = (f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_3D\nNODE_COORD_SECTION\n"
            + "".join(f"{i + 1} {x:.1f} {y:.1f} {z:.1f}\n" for i, (x, y, z) in enumerate(q)))
    sol = _elkai.solve_problem(_params(runs, max_trials, seed), text)
    return _rotate(np.asarray(sol, int) - 1)


def morton_order(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """Cheap tour: visiting order along a 3D Z-order (Morton) curve, O(n log n)."""
    p = np.asarray(points, float)
    lo, hi = p.min(axis=0), p.max(axis=0)
    q = ((p - lo) / np.maximum(hi - lo, 1e-9) * (2**bits - 1)).astype(np.int64)
    code = np.zeros(len(p), np.int64)
    for b in range(bits):
        for k in range(3):
            code |= ((q[:, k] >> b) & 1) << (3 * b + k)
    return np.argsort(code, kind="stable")


def cycle_cost(order: np.ndarray, cost: np.ndarray) -> float:
    order = np.asarray(order, int)
    return float(cost[order, np.roll(order, -1)].sum())


@dataclass
class Split:
    """Sorties as inclusive index ranges into the tour order (excluding the depot)."""

    ranges: list[tuple[int, int]]
    times: list[float]
    initial_swap: bool
    total_s: float  # sum of sortie times plus swaps between (and before, if initial_swap)


@nb.njit(cache=True)
def _split_dp(to_depot, S, R, fixed_s, budget_first, budget, swap_s, max_nodes):
    """The DP of :func:`split_sorties` (``max_nodes`` < 0: no limit): ``best[k]``, the least
    time serving nodes 0..k−1, the start ``arg[k]`` of its last sortie (the first one on
    ties) and ``swap0[k]``, whether that sortie is the first after an initial swap."""
    n = len(to_depot)
    best = np.full(n + 1, np.inf)
    best[0] = 0.0
    arg = np.full(n + 1, -1, np.int64)
    swap0 = np.zeros(n + 1, np.bool_)
    for j in range(n):
        bk, kk, t0 = np.inf, 0, 0.0
        for i in range(j + 1):
            t = fixed_s + to_depot[i] + (S[j] - S[i]) + (R[j + 1] - R[i]) + to_depot[j]
            if i == 0:
                t0 = t
            ok = t <= (budget if i > 0 else budget_first) + 1e-9
            if max_nodes >= 0 and j + 1 - i > max_nodes:
                ok = False
            if ok:
                tot = best[i] + t + (swap_s if i > 0 else 0.0)
                if tot < bk:
                    bk, kk = tot, i
        alt = np.inf  # the first sortie after an initial swap
        if t0 <= budget + 1e-9 and (max_nodes < 0 or j + 1 <= max_nodes):
            alt = t0 + swap_s
        if alt < bk:
            best[j + 1], arg[j + 1], swap0[j + 1] = alt, 0, True
        else:
            best[j + 1], arg[j + 1] = bk, kk
    return best, arg, swap0


def split_sorties(to_depot: np.ndarray, step: np.ndarray, service: np.ndarray, fixed_s: float,
                  budget_first: float, budget: float, swap_s: float, ids=None,
                  max_nodes: int | None = None) -> Split:
    """Optimal partition of a fixed visiting order into consecutive sorties from the depot.

    ``to_depot[i]``: time depot -> node i (= node i -> depot); ``step[i]``: time node i ->
    node i+1 (len n−1); ``service[i]``: time spent at node i; ``fixed_s``: per-sortie overhead.
    Sortie i..j takes ``fixed + to_depot[i] + sum(step[i:j]) + sum(service[i..j]) +
    to_depot[j]``; it must fit ``budget_first`` when it is the first one (or ``budget`` after an
    initial battery swap), ``budget`` otherwise, and hold at most ``max_nodes`` nodes (a mission
    app's waypoint limit). Minimises total time including swaps.
    """
    n = len(to_depot)
    S = np.concatenate([[0.0], np.cumsum(step)])  # S[k] = time node 0 -> node k along order
    R = np.concatenate([[0.0], np.cumsum(service)])
    single = fixed_s + 2 * to_depot + service
    bad = np.nonzero(single > budget + 1e-9)[0]
    if len(bad):
        k = int(bad[0])
        name = f"viewpoint {ids[k]}" if ids is not None else f"node {k}"
        raise InfeasibleError(f"{name} needs {single[k]:.0f} s out and back, more than a full "
                              f"battery gives ({budget:.0f} s after reserve)", "route",
                              "move the airport closer or use a drone with more endurance")
    best, arg, swap0 = _split_dp(np.ascontiguousarray(to_depot, float), S, R, float(fixed_s),
                                 float(budget_first), float(budget), float(swap_s),
                                 -1 if max_nodes is None else int(max_nodes))
    if not np.isfinite(best[n]):
        raise InfeasibleError("no split of the tour fits the battery", "route",
                              "raise endurance or lower reserve_frac")
    ranges, j = [], n
    initial = False
    while j > 0:
        i = int(arg[j])
        ranges.append((i, j - 1))
        if i == 0:
            initial = bool(swap0[j])
        j = i
    ranges.reverse()
    times = [float(fixed_s + to_depot[i] + S[j] - S[i] + R[j + 1] - R[i] + to_depot[j])
             for i, j in ranges]
    return Split(ranges=ranges, times=times, initial_swap=initial, total_s=float(best[n]))
