"""Greedy weighted set multicover: the fewest views so each sample has its demanded views.

Lazy ("CELF") greedy on a sparse sample x view incidence matrix: a view's gain is the number
of samples it covers that still need a view; gains only shrink, so a popped view whose
recomputed gain still beats the next one in the heap is the true greedy choice. The greedy
is an H(max coverage)-approximation of the optimum (Dobson 1982). A reverse pass then drops
views whose samples all keep their demand without them. The heap loop is compiled
(:func:`skyplan.geometry.selection.lazy_multicover`).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from skyplan.geometry.selection import lazy_multicover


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
    return np.sort(lazy_multicover(A.indptr, A.indices, demand, prune))
