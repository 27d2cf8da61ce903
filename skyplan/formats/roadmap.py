"""The safe-space roadmap's edge tests of a plan's map (``WS/viewpoints_roadmap.npz``):
``stride`` (int64, the lattice stride in voxels), ``passed_delta`` (int64, the sorted keys
``a * n + b`` of the lattice edges whose dense segment test passed, ``n`` lattice nodes, as
differences: the first key, then each key minus the one before; older files hold the keys
themselves as ``passed``) and,
optionally, ``labels`` (int32, one per lattice node in C order: the connected component of
the roadmap, numbered by first node; -1 where the node is not admissible). The map they ran
on is kept apart (``WS/viewpoints_map.npz``). Used by
:class:`skyplan.geometry.paths.FreeSpace` to skip tests an incremental replan can reuse and
to update the components only around the change."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyplan.fileio import atomic_path
from skyplan.formats.voxels import VoxelMap


@dataclass
class EdgeTests:
    """The dense segment tests a roadmap ran, to reuse on a changed map (incremental
    replanning): the map they read, the lattice stride, the sorted keys ``a * n + b``
    (lattice flat indices, ``n`` lattice nodes) of the edges that passed and, once known, the
    roadmap's component per lattice node."""

    grid: VoxelMap
    stride: int
    passed: np.ndarray
    labels: np.ndarray | None = None  # component per lattice node (C order), -1: none


def write_edge_tests(path: str | Path, tests: EdgeTests) -> None:
    """The stride, passed keys and labels of ``tests`` as .npz (atomically; the map is kept
    apart)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        extra = {} if tests.labels is None else {"labels": np.asarray(tests.labels, np.int32)}
        delta = np.diff(np.asarray(tests.passed, np.int64), prepend=np.int64(0))
        np.savez_compressed(fh, stride=np.int64(tests.stride), passed_delta=delta, **extra)


def read_edge_tests(path: str | Path, grid: VoxelMap) -> EdgeTests | None:
    """The tests :func:`write_edge_tests` wrote, run on ``grid``; None when unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            labels = np.asarray(z["labels"], np.int32) if "labels" in z.files else None
            passed = (np.cumsum(np.asarray(z["passed_delta"], np.int64))
                      if "passed_delta" in z.files else np.asarray(z["passed"], np.int64))
            return EdgeTests(grid, int(z["stride"]), passed, labels)
    except (OSError, KeyError, ValueError, EOFError):
        return None
