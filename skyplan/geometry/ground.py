"""The ground of a fused map, told from the map itself (``viewpoints.targets: structure``).

A terrain raster: per cell of ``cell`` metres the lowest up-facing fused point (normal within
``UP_DEG`` of +z). Neighbouring cells (8-neighbourhood) whose heights differ by at most
``step`` metres join one surface; the ground is the largest such surface (most cells; ties:
the lowest) together with every other surface whose cells all lie within ``step`` of the
ground's height there (the plane through its 16 nearest ground cells): courtyards and yards
walled off by buildings, on sloped sites too. A roof is cut off from the ground by its
facades (a jump far above ``step``), a plinth or low wall by its own height. A point is
ground when its cell is a ground cell and it faces up at most ``height`` above the cell's
terrain height, or lies more than ``height`` below it (the rim of a ground slab, noise under
the terrain).
Limits: terrain steps higher than ``step`` (terraces, retaining walls) make the upper level
structure; a roof reached from the ground by small steps (a ramp) would count as ground; a
map cropped so tightly that one roof has more cells than the ground picks the roof.
"""

from __future__ import annotations

import math

import numpy as np

UP_DEG = 30.0          # an up-facing point: normal within this of +z


def terrain_cells(points: np.ndarray, normals: np.ndarray, cell: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cell index per point (-1: none), cell (i, j) of every occupied cell, its lowest
    up-facing height); cells are those holding an up-facing point."""
    up = normals[:, 2] >= math.cos(math.radians(UP_DEG))
    if not up.any():
        return np.full(len(points), -1), np.zeros((0, 2), np.int64), np.zeros(0)
    ij = np.floor(points[:, :2] / cell).astype(np.int64)
    cells, inv = np.unique(ij[up], axis=0, return_inverse=True)
    zmin = np.full(len(cells), np.inf)
    np.minimum.at(zmin, inv.ravel(), points[up, 2])
    # the cell of every point (not only the up-facing ones), -1 where no up-facing point is
    key = cells[:, 0] * (1 << 32) + cells[:, 1]
    kp = ij[:, 0] * (1 << 32) + ij[:, 1]
    pos = np.searchsorted(key, kp)
    pos = np.minimum(pos, len(key) - 1)
    cid = np.where(key[pos] == kp, pos, -1)
    return cid, cells, zmin


def ground_cells(cells: np.ndarray, zmin: np.ndarray, step: float) -> np.ndarray:
    """Which terrain cells are ground (see the module docstring)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(cells)
    if n == 0:
        return np.zeros(0, bool)
    key = cells[:, 0] * (1 << 32) + cells[:, 1]         # sorted (np.unique's order)
    a_all, b_all = [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        kn = (cells[:, 0] + di) * (1 << 32) + cells[:, 1] + dj
        pos = np.minimum(np.searchsorted(key, kn), n - 1)
        ok = (key[pos] == kn) & (np.abs(zmin[pos] - zmin) <= step)
        a_all.append(np.flatnonzero(ok))
        b_all.append(pos[ok])
    a, b = np.concatenate(a_all), np.concatenate(b_all)
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    ncomp, lab = connected_components(g, directed=False)
    size = np.bincount(lab, minlength=ncomp)
    low = np.full(ncomp, np.inf)
    np.minimum.at(low, lab, zmin)
    main = np.lexsort((low, -size))[0]              # most cells, then the lowest
    main_cells = np.flatnonzero(lab == main)
    others = np.flatnonzero(lab != main)
    bad = np.zeros(ncomp, bool)                     # a surface with a cell off the terrain
    if len(others):
        off = np.abs(zmin[others] - terrain_at(cells[main_cells], zmin[main_cells],
                                               cells[others])) > step
        bad[lab[others[off]]] = True
    return ~bad[lab]


def terrain_at(cells: np.ndarray, z: np.ndarray, query: np.ndarray, k: int = 16) -> np.ndarray:
    """Height at the ``query`` cells of the plane fitted (least squares) to the ``k``
    nearest of ``cells`` (heights ``z``); a small ridge on the slope keeps collinear
    neighbours at their mean height."""
    from scipy.spatial import cKDTree

    k = min(k, len(cells))
    _, nn = cKDTree(cells.astype(float)).query(query.astype(float), k=k)
    nn = nn.reshape(len(query), k)
    d = (cells[nn] - query[:, None, :]).astype(float)            # (M, k, 2), query at 0
    A = np.concatenate([np.ones((len(query), k, 1)), d], axis=2)  # (M, k, 3)
    AtA = np.einsum("mki,mkj->mij", A, A)
    AtA[:, 1, 1] += 1e-3 * k
    AtA[:, 2, 2] += 1e-3 * k
    beta = np.linalg.solve(AtA, np.einsum("mki,mk->mi", A, z[nn])[:, :, None])[:, :, 0]
    return beta[:, 0]


def ground_mask(points: np.ndarray, normals: np.ndarray, cell: float, step: float,
                height: float) -> np.ndarray:
    """True for the fused points that are ground (see the module docstring)."""
    points = np.asarray(points, float).reshape(-1, 3)
    normals = np.asarray(normals, float).reshape(-1, 3)
    cid, cells, zmin = terrain_cells(points, normals, cell)
    if len(cells) == 0:
        return np.zeros(len(points), bool)
    g = ground_cells(cells, zmin, step)
    has = cid >= 0
    out = np.zeros(len(points), bool)
    c = cid[has]
    z = points[has, 2]
    up = normals[has, 2] >= math.cos(math.radians(UP_DEG))
    t = zmin[c]
    out[has] = g[c] & ((up & (z <= t + height)) | (z < t - height))
    return out
