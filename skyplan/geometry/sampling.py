"""Even sampling of dense surface clouds and of triangle meshes.

:func:`even_subsample` picks a *maximal Poisson-disk* subset of a dense surface cloud:
no two picks closer than a radius ``rr`` (no clumps) and every input point within ``rr`` of a
pick (no gaps). It runs fully vectorised with the phase-grid scheme of Wei (2008), "Parallel
Poisson disk sampling": cells of side ``rr/sqrt(3)`` (one pick per cell at most), processed in
27 phases so that cells of one phase are more than ``rr`` apart and can be decided at once.
The radius is chosen so that the pick *density* on a plane equals one per ``spacing**2``
(the overlap grid's density): a saturated random disk packing in 2-D has a pick every
``DENSITY_K * rr**2`` of area (measured, see docs/algorithms.md).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# Area per pick of the maximal phase-grid Poisson-disk set on a plane, in units of rr**2.
# Measured on 40 m x 40 m planes at random orientations (tests/test_viewpoints.py checks it).
DENSITY_K = 1.48
NEAR_PICKS = 8      # picks within rr looked at for a same-side conflict
SAME_SIDE = -0.5    # n_i·n_j above this: same side (opposite faces of a slab are ~ -1)


def canonical_order(points: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """Permutation sorting ``points`` (N, 3) by x, then y, then z (ties by ``extra`` columns).

    Open3D's extraction kernels emit points in hash-map and thread order, which changes from
    call to call; the exact float values do not, so sorting them gives one canonical order.
    """
    keys = [np.asarray(points)[:, c] for c in range(3)]
    if extra is not None:
        keys += [np.asarray(extra)[:, c] for c in range(np.asarray(extra).shape[1])]
    return np.lexsort(keys[::-1])


def disk_radius_for_spacing(spacing: float) -> float:
    """Poisson-disk radius whose pick density on a plane is one per ``spacing**2``."""
    return float(spacing) / np.sqrt(DENSITY_K)


def even_subsample(points: np.ndarray, spacing: float, seed: int = 0,
                   normals: np.ndarray | None = None, max_rounds: int = 8) -> np.ndarray:
    """Indices of an even subset of ``points`` (N, 3): one pick per ``spacing**2`` of surface.

    With ``normals``, two points conflict only when they are closer than rr *and* face the
    same side (n_i·n_j > −0.5, within 120°), so the two faces of a thin wall or slab do not
    suppress each other while a rounded edge, and the odd noisy normal of a fused surface,
    is still sampled once; a cell then takes one pick per round until no candidate is left.
    The result depends on the point set, not on its order: the points are put in
    :func:`canonical_order` before the seeded draws.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64)
    rr = disk_radius_for_spacing(spacing)
    cell = rr / np.sqrt(3.0)
    nrm = None if normals is None else np.asarray(normals, float)
    canon = canonical_order(pts, nrm)
    pts = pts[canon]
    nrm = None if nrm is None else nrm[canon]
    rng = np.random.default_rng(seed)
    ijk = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    cell_id = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    phase = (ijk[:, 0] % 3) * 9 + (ijk[:, 1] % 3) * 3 + (ijk[:, 2] % 3)
    order = rng.permutation(len(pts))          # random choice inside each cell
    alive = np.ones(len(pts), bool)            # neither picked nor within rr of a pick
    picked: list[np.ndarray] = []
    tree = None
    pick_n = None
    phases = rng.permutation(27)
    for _ in range(max_rounds if normals is not None else 1):
        for ph in phases:
            cand = order[(phase[order] == ph) & alive[order]]
            if len(cand) == 0:
                continue
            if tree is not None:
                if nrm is None:
                    d, _ = tree.query(pts[cand], k=1, distance_upper_bound=rr)
                    near = np.isfinite(d)
                else:
                    d, j = tree.query(pts[cand], k=NEAR_PICKS, distance_upper_bound=rr)
                    hit = np.isfinite(d)
                    pn = pick_n[np.where(hit, j, 0)]
                    near = np.any(hit & (np.einsum("nkc,nc->nk", pn, nrm[cand]) > SAME_SIDE),
                                  axis=1)
                alive[cand[near]] = False
                cand = cand[~near]
                if len(cand) == 0:
                    continue
            _, first = np.unique(cell_id[cand], return_index=True)
            new = cand[first]
            alive[new] = False
            picked.append(new)
            allp = np.concatenate(picked)
            tree = cKDTree(pts[allp])
            if nrm is not None:
                pick_n = nrm[allp]
        if not alive.any():
            break
    return np.sort(canon[np.concatenate(picked)]) if picked else np.zeros(0, dtype=np.int64)


def sample_mesh_area(vertices: np.ndarray, triangles: np.ndarray, n: int, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Area-proportional samples on a triangle mesh.

    Returns ``(points (n,3), triangle index (n,), unit normals (n,3), area per sample)``.
    Triangles get ``floor(n * a_i / A + u)`` samples (systematic allocation, unbiased area
    fractions), placed uniformly inside each triangle.
    """
    v = np.asarray(vertices, float)
    t = np.asarray(triangles, np.int64)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    cr = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cr, axis=1)
    total = 0.5 * float(area2.sum())
    if total <= 0 or n <= 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 3)), 0.0
    rng = np.random.default_rng(seed)
    cum = np.concatenate([[0.0], np.cumsum(area2)]) / area2.sum() * n
    marks = rng.random() + np.arange(n)
    tri = np.searchsorted(cum, marks, side="right") - 1
    tri = np.clip(tri, 0, len(t) - 1)
    r1, r2 = rng.random(len(tri)), rng.random(len(tri))
    s1 = np.sqrt(r1)
    w0, w1, w2 = 1 - s1, s1 * (1 - r2), s1 * r2
    p = w0[:, None] * a[tri] + w1[:, None] * b[tri] + w2[:, None] * c[tri]
    nrm = cr[tri] / np.maximum(area2[tri], 1e-300)[:, None]
    return p, tri, nrm, total / len(tri)
