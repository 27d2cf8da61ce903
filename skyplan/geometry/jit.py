"""numba, set up once for every compiled module of skyplan: ``from skyplan.geometry.jit import nb``.

The TBB threading layer of the installed numba wants a newer TBB than the system's;
workqueue is numba's own, always present, and enough for the few cores used here. (It may not
be entered from two Python threads at once: Dask workers run one task thread each.)
"""

from __future__ import annotations

import os

import numba as nb

nb.config.THREADING_LAYER = "workqueue"

__all__ = ["default_threads", "nb"]


def default_threads() -> int:
    """Worker threads of skyplan's parallel kernels and Open3D's ray casts: OMP_NUM_THREADS
    when set (as Open3D's own kernels; a Dask worker's share of the cores), else the CPUs."""
    try:
        n = int(os.environ.get("OMP_NUM_THREADS", "0"))
    except ValueError:
        n = 0
    return max(1, n or (os.cpu_count() or 1))

