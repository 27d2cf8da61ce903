"""The view graph's surface points of a plan (``WS/viewpoints_graph.npz``): ``points`` and
``normals`` (float64, (N, 3) each), the even subset of the fused surface on which the
viewpoints step counted the view graph's shared areas (:func:`skyplan.steps.viewpoints.
graph_points`). An incremental replan keeps those where the map did not change and draws
new ones only around the change (docs/algorithms.md, "Incremental replanning")."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skyplan.fileio import atomic_path


def write_graph_points(path: str | Path, points: np.ndarray, normals: np.ndarray) -> None:
    """``points`` and ``normals`` as .npz (atomically, uncompressed: float64 in full)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, points=np.asarray(points, np.float64).reshape(-1, 3),
                 normals=np.asarray(normals, np.float64).reshape(-1, 3))


def read_graph_points(path: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    """The points and normals :func:`write_graph_points` wrote; None when unreadable or
    malformed."""
    try:
        with np.load(path, allow_pickle=False) as z:
            p = np.asarray(z["points"], np.float64)
            n = np.asarray(z["normals"], np.float64)
    except (OSError, KeyError, ValueError, EOFError):
        return None
    if p.ndim != 2 or p.shape[1:] != (3,) or n.shape != p.shape or \
            not (np.isfinite(p).all() and np.isfinite(n).all()):
        return None
    return p, n
