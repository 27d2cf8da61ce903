"""The safe-space roadmap's edge tests of a plan's map (``WS/viewpoints_roadmap.npz``):
``stride`` (int64, the lattice stride in voxels) and ``passed`` (int64, sorted keys
``a * n + b`` of the lattice edges whose dense segment test passed; ``n`` lattice nodes).
The map they ran on is kept apart (``WS/viewpoints_map.npz``). Used by
:class:`skyplan.geometry.paths.FreeSpace` to skip tests an incremental replan can reuse."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyplan.fileio import atomic_path
from skyplan.formats.voxels import VoxelMap


@dataclass
class EdgeTests:
    """The dense segment tests a roadmap ran, to reuse on a changed map (incremental
    replanning): the map they read, the lattice stride, and the sorted keys ``a * n + b``
    (lattice flat indices, ``n`` lattice nodes) of the edges that passed."""

    grid: VoxelMap
    stride: int
    passed: np.ndarray


def write_edge_tests(path: str | Path, tests: EdgeTests) -> None:
    """The stride and passed keys of ``tests`` as .npz (atomically; the map is kept apart)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, stride=np.int64(tests.stride),
                            passed=np.asarray(tests.passed, np.int64))


def read_edge_tests(path: str | Path, grid: VoxelMap) -> EdgeTests | None:
    """The tests :func:`write_edge_tests` wrote, run on ``grid``; None when unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return EdgeTests(grid, int(z["stride"]), np.asarray(z["passed"], np.int64))
    except (OSError, KeyError, ValueError, EOFError):
        return None
