"""numba, set up once for every compiled module of skyplan: ``from skyplan.geometry.jit import nb``.

The TBB threading layer of the installed numba wants a newer TBB than the system's;
workqueue is numba's own, always present, and enough for the few cores used here. (It may not
be entered from two Python threads at once: Dask workers run one task thread each.)
"""

from __future__ import annotations

import numba as nb

nb.config.THREADING_LAYER = "workqueue"

__all__ = ["nb"]
