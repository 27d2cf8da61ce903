"""The three-stage pipeline timeline of paper §4.2 / Fig. 5b, eq. 11 and the choice of N (§5.3).

Stage 1 (exploration), stage 2 (capture by N drones together) and stage 3 (reconstruction)
each work on one block at a time, blocks in order: block i's stage s starts when block i's
stage s−1 and block i−1's stage s are both done (a permutation flow shop). With every stage
time equal to T this gives exactly eq. 11, ``T_total = (B_num + P_num − 1) · T_p_max``;
otherwise eq. 11 (with ``T_p_max`` the longest stage of any block) is an upper bound and the
simulated timeline is the real makespan.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

P_NUM = 3


def simulate(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(start, end), each (B, 3), of the flow shop with stage times ``t`` (B, 3)."""
    t = np.asarray(t, float).reshape(-1, P_NUM)
    start = np.zeros_like(t)
    end = np.zeros_like(t)
    for b in range(len(t)):
        for s in range(P_NUM):
            start[b, s] = max(end[b - 1, s] if b else 0.0, end[b, s - 1] if s else 0.0)
            end[b, s] = start[b, s] + t[b, s]
    return start, end


def makespan(t: np.ndarray) -> float:
    t = np.asarray(t, float).reshape(-1, P_NUM)
    return float(simulate(t)[1][-1, -1]) if len(t) else 0.0


def eq11(t: np.ndarray) -> float:
    """Paper eq. 11: (B_num + P_num − 1) · T_p_max."""
    t = np.asarray(t, float).reshape(-1, P_NUM)
    return float((len(t) + P_NUM - 1) * t.max()) if len(t) else 0.0


def curve(t1: np.ndarray, t2_of_n: Callable[[int], np.ndarray], t3: np.ndarray, n_max: int
          ) -> list[tuple[int, float, float]]:
    """(N, simulated T_total, eq. 11) for N = 1 .. n_max capture drones."""
    out = []
    for n in range(1, n_max + 1):
        t = np.column_stack([t1, t2_of_n(n), t3])
        out.append((n, makespan(t), eq11(t)))
    return out


def choose_n(totals: list[float], min_gain: float) -> int:
    """The smallest N (1-based) beyond which no larger N shortens T_total by more than
    ``min_gain`` of T_total(N)."""
    totals = list(totals)
    for i, tn in enumerate(totals):
        if all(tn - tm <= min_gain * tn for tm in totals[i + 1:]):
            return i + 1
    return len(totals)
