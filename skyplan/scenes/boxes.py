"""Closed, watertight meshes of unions of axis-aligned boxes (the built-in buildings).

The boxes' faces define a rectilinear grid (refined so no cell is longer than ``max_cell``);
every grid cell is either solid (it carries the id of the last box that covers it) or empty
(a box with part ``-1`` carves space out again, e.g. a courtyard). The surface is the set of
grid faces between a solid and an empty cell, oriented outwards, with vertices shared on the
grid lattice — so the mesh has no hidden interior faces and every edge has two triangles as
long as no two solids touch only along an edge.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

GROUND_THICKNESS_M = 0.5  # the ground slab of the built-in scenes
UP_EPS = 0.01  # m: a downward face above this height is an underside (eave, overhang)


@dataclass(frozen=True)
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    part: int  # id of the solid part (>= 0) or -1 to carve empty space


@dataclass
class FaceInfo:
    """Per-face facts a labeller uses: solid part, axis (0 x, 1 y, 2 z), outward sign, centre."""

    part: np.ndarray
    axis: np.ndarray
    sign: np.ndarray
    center: np.ndarray


def _grid_lines(values: np.ndarray, max_cell: float) -> np.ndarray:
    v = np.unique(np.round(values, 6))
    gaps = np.diff(v)
    n = np.maximum(1, np.ceil(gaps / max_cell - 1e-9).astype(int))
    pieces = [np.linspace(a, b, k, endpoint=False)
              for a, b, k in zip(v[:-1], v[1:], n, strict=True)]
    return np.concatenate([*pieces, v[-1:]])


def mesh_boxes(boxes: list[Box], max_cell: float,
               labeller: Callable[[FaceInfo], np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh the union of ``boxes`` -> (vertices (N,3), triangles (M,3) int32, labels (M,))."""
    lo = np.array([b.lo for b in boxes], float)
    hi = np.array([b.hi for b in boxes], float)
    lines = [_grid_lines(np.concatenate([lo[:, a], hi[:, a]]), max_cell) for a in range(3)]
    shape = tuple(len(g) - 1 for g in lines)
    occ = np.full(shape, -1, dtype=np.int32)
    for b, l_, h_ in zip(boxes, lo, hi, strict=True):
        sl = tuple(slice(np.searchsorted(g, l_[a] - 1e-6), np.searchsorted(g, h_[a] - 1e-6))
                   for a, g in enumerate(lines))
        occ[sl] = b.part
    pad = np.pad(occ, 1, constant_values=-1)
    lattice = np.array([len(g) for g in lines])
    quads, parts, axes, signs = [], [], [], []
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        lo_cell = np.take(pad, np.arange(pad.shape[a] - 1), axis=a)
        hi_cell = np.take(pad, np.arange(1, pad.shape[a]), axis=a)
        for sign, solid, empty in ((1, lo_cell, hi_cell), (-1, hi_cell, lo_cell)):
            idx = np.argwhere((solid >= 0) & (empty < 0))  # in padded index space
            if not len(idx):
                continue
            # plane index along a: idx[a]; the other two axes span cells idx-1 .. idx
            q = np.zeros((len(idx), 4, 3), dtype=np.int64)
            q[:, :, a] = idx[:, None, a]
            q[:, :, b] = idx[:, None, b] - 1 + corners[None, :, 0]
            q[:, :, c] = idx[:, None, c] - 1 + corners[None, :, 1]
            if sign < 0:
                q = q[:, ::-1]
            quads.append(q)
            parts.append(solid[tuple(idx.T)])
            axes.append(np.full(len(idx), a))
            signs.append(np.full(len(idx), sign))
    q = np.concatenate(quads)
    flat = (q[..., 0] * lattice[1] + q[..., 1]) * lattice[2] + q[..., 2]
    used, inverse = np.unique(flat, return_inverse=True)
    inverse = inverse.reshape(flat.shape)
    ijk = np.stack(np.unravel_index(used, tuple(lattice)), axis=1)
    verts = np.stack([lines[a][ijk[:, a]] for a in range(3)], axis=1)
    tris = np.concatenate([inverse[:, [0, 1, 2]], inverse[:, [0, 2, 3]]]).astype(np.int32)
    info = FaceInfo(part=np.concatenate(parts), axis=np.concatenate(axes),
                    sign=np.concatenate(signs), center=verts[inverse].mean(axis=1))
    face_labels = np.asarray(labeller(info), dtype=np.int32)
    labels = np.concatenate([face_labels, face_labels])
    return verts, tris, labels
