"""Checked readers for the PLY/OBJ meshes and point clouds of a workspace.

Open3D and its RPly reader print their complaints about a damaged file straight to the C-level
stderr; :func:`native_quiet` routes them away (``--debug`` keeps them), and the readers turn an
empty, truncated or non-finite result into one :class:`~skyplan.errors.InputError` that names
the file that is damaged.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from skyplan.errors import InputError
from skyplan.ui import is_debug


@contextlib.contextmanager
def native_quiet() -> Iterator[None]:
    """Silence Open3D's log and the C-level stderr (RPly) for the duration (not with --debug)."""
    import open3d as o3d

    if is_debug():
        yield
        return
    level = o3d.utility.get_verbosity_level()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
    finally:
        os.close(saved)
        o3d.utility.set_verbosity_level(level)


def read_mesh(path: str | Path, what: str = "mesh",
              fix: str = "rerun the step that wrote it") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (float64) and triangles (int64) of a mesh file, checked."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise InputError(f"missing {what}", str(path), "run the step that writes it first")
    with native_quiet():
        mesh = o3d.io.read_triangle_mesh(str(path))
    v = np.asarray(mesh.vertices, dtype=float)
    t = np.asarray(mesh.triangles, dtype=np.int64)
    if len(v) == 0 or len(t) == 0:
        raise InputError(f"{what} is empty, truncated or not a mesh", str(path), fix)
    if t.min() < 0 or t.max() >= len(v) or not np.all(np.isfinite(v)):
        raise InputError(f"{what} is damaged (bad indices or non-finite vertices)", str(path),
                         fix)
    return v, t


def read_points(path: str | Path, what: str = "point cloud",
                fix: str = "rerun the step that wrote it"):
    """An ``open3d.geometry.PointCloud`` read from a file, checked non-empty and finite."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise InputError(f"missing {what}", str(path), "run the step that writes it first")
    with native_quiet():
        pcd = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pcd.points)
    if len(pts) == 0:
        raise InputError(f"{what} is empty, truncated or not a point cloud", str(path), fix)
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{what} has non-finite points", str(path), fix)
    return pcd
