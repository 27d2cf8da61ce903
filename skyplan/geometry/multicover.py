"""Greedy weighted set multicover: the fewest views so each sample has its demanded views.

Lazy ("CELF") greedy on a sparse sample x view incidence matrix: a view's gain is the number
of samples it covers that still need a view; gains only shrink, so a popped view whose
recomputed gain still beats the next one in the heap is the true greedy choice. The greedy
is an H(max coverage)-approximation of the optimum (Dobson 1982). A reverse pass then drops
views whose samples all keep their demand without them.
"""

from __future__ import annotations

import heapq

import numpy as np
from scipy import sparse


def greedy_multicover(view: np.ndarray, sample: np.ndarray, n_views: int, n_samples: int,
                      demand: np.ndarray, prune: bool = True) -> np.ndarray:
    """Indices of selected views (sorted) so each sample gets ``demand[i]`` covering views.

    ``(view[i], sample[i])`` are the coverage pairs. ``demand`` must not exceed each sample's
    number of covering views (so the demand is satisfiable).
    """
    if len(view) == 0:
        return np.zeros(0, dtype=np.int64)
    A = sparse.csc_matrix((np.ones(len(view), np.int8), (sample, view)),
                          shape=(n_samples, n_views))
    A.sum_duplicates()
    A.data[:] = 1
    indptr, rows = A.indptr, A.indices
    need = np.asarray(demand, dtype=np.int64).copy()
    gains = np.diff(indptr) * 1.0
    heap = [(-g, j) for j, g in enumerate(gains) if g > 0]
    heapq.heapify(heap)
    chosen: list[int] = []
    while heap:
        g, j = heapq.heappop(heap)
        r = rows[indptr[j]:indptr[j + 1]]
        true = int(np.count_nonzero(need[r] > 0))
        if true == 0:
            continue
        if heap and -heap[0][0] > true:
            heapq.heappush(heap, (-true, j))
            continue
        chosen.append(j)
        need[r] -= 1
    sel = np.array(chosen, dtype=np.int64)
    if prune and len(sel):
        sel = _prune(A, sel, np.asarray(demand, np.int64))
    return np.sort(sel)


def _prune(A: sparse.csc_matrix, sel: np.ndarray, demand: np.ndarray) -> np.ndarray:
    """Drop selected views (latest first) whose removal keeps every demand met."""
    indptr, rows = A.indptr, A.indices
    have = np.bincount(rows[np.concatenate([np.arange(indptr[j], indptr[j + 1]) for j in sel])],
                       minlength=A.shape[0])
    keep = np.ones(len(sel), bool)
    for t in range(len(sel) - 1, -1, -1):
        r = rows[indptr[sel[t]]:indptr[sel[t] + 1]]
        if np.all(have[r] - 1 >= demand[r]):
            have[r] -= 1
            keep[t] = False
    return sel[keep]
