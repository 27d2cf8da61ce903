"""``WS/plan.ply``: camera frusta and routes as coloured line segments, for any 3D viewer.

ASCII PLY 1.0: ``element vertex`` (x, y, z float, red, green, blue uchar; ENU metres) and
``element edge`` (vertex1, vertex2 int, red, green, blue uchar) — the edge element MeshLab and
CloudCompare draw as lines. Colours: one per drone (frusta and routes alike).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skyplan.errors import InputError
from skyplan.fileio import write_text


def write_plan_ply(path: str | Path, points: np.ndarray, colors: np.ndarray) -> None:
    """Segments ``points[2i] -> points[2i+1]`` (N, 3) with ``colors`` (N, 3) uint8 per point."""
    p = np.asarray(points, float).reshape(-1, 3)
    c = np.asarray(colors, np.uint8).reshape(-1, 3)
    n = len(p) // 2
    head = ["ply", "format ascii 1.0", "comment skyplan plan: camera frusta and routes (ENU m)",
            f"element vertex {len(p)}", "property float x", "property float y",
            "property float z", "property uchar red", "property uchar green",
            "property uchar blue", f"element edge {n}", "property int vertex1",
            "property int vertex2", "property uchar red", "property uchar green",
            "property uchar blue", "end_header"]
    verts = [f"{x:.4f} {y:.4f} {z:.4f} {r} {g} {b}" for (x, y, z), (r, g, b) in
             zip(p.tolist(), c.tolist(), strict=True)]
    edges = [f"{2 * i} {2 * i + 1} {r} {g} {b}" for i, (r, g, b) in enumerate(c[::2].tolist())]
    write_text(path, "\n".join(head + verts + edges) + "\n")


def read_plan_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N, 3), colors (N, 3), edges (M, 2)) of a plan PLY."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
        end = lines.index("end_header")
        counts = {ln.split()[1]: int(ln.split()[2]) for ln in lines[:end]
                  if ln.startswith("element")}
        nv, ne = counts["vertex"], counts["edge"]
        v = np.array([ln.split() for ln in lines[end + 1:end + 1 + nv]], float).reshape(-1, 6)
        e = np.array([ln.split() for ln in lines[end + 1 + nv:end + 1 + nv + ne]],
                     int).reshape(-1, 5)
    except (OSError, ValueError, KeyError) as err:
        raise InputError(f"unreadable plan PLY ({err})", str(path),
                         "rerun `skyplan report`") from err
    return v[:, :3], v[:, 3:].astype(np.uint8), e[:, :2]
