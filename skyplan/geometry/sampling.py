"""Even sampling of dense surface clouds and of triangle meshes.

:func:`even_subsample` picks a *maximal Poisson-disk* subset of a dense surface cloud:
no two picks closer than a radius ``rr`` (no clumps) and every input point within ``rr`` of a
pick (no gaps). Points are visited in the 27-phase order of Wei (2008), "Parallel Poisson
disk sampling" (cells of side ``rr/sqrt(3)``; cells of one phase are more than ``rr`` apart),
randomly inside a phase, and picked unless an earlier pick is within ``rr`` — a compiled
sequential dart throw on a hash grid, one pass, linear in the points.
The radius is chosen so that the pick *density* on a plane equals one per ``spacing**2``
(the overlap grid's density): a saturated random disk packing in 2-D has a pick every
``DENSITY_K * rr**2`` of area (measured, see docs/algorithms.md).
"""

from __future__ import annotations

import numpy as np

from skyplan.geometry.jit import nb

# Area per pick of the maximal Poisson-disk set on a plane, in units of rr**2. Measured on
# 40 m x 40 m planes (1.47-1.52 over seeds and spacings; tests/test_viewpoints.py checks it).
DENSITY_K = 1.48
SAME_SIDE = -0.5    # n_i·n_j above this: same side (opposite faces of a slab are ~ -1)


def canonical_order(points: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """Permutation sorting ``points`` (N, 3) by x, then y, then z (ties by ``extra`` columns).

    Open3D's extraction kernels emit points in hash-map and thread order, which changes from
    call to call; the exact float values do not, so sorting them gives one canonical order.
    """
    keys = [np.asarray(points)[:, c] for c in range(3)]
    if extra is not None:
        keys += [np.asarray(extra)[:, c] for c in range(np.asarray(extra).shape[1])]
    if is_sorted(keys):  # (fuse writes its surface sorted: the stable sort would not move it)
        return np.arange(len(keys[0]), dtype=np.intp)
    return np.lexsort(keys[::-1])


def is_sorted(keys: list[np.ndarray]) -> bool:
    """Whether rows already stand in lexicographic order of ``keys`` (first key first),
    ties allowed: then the stable :func:`numpy.lexsort` is the identity. NaN never counts
    as ordered (lexsort puts it last), so a key with NaN falls through to the sort."""
    n = len(keys[0]) if keys else 0
    if n < 2:
        return True
    tied = np.ones(n - 1, bool)        # consecutive rows equal on every key so far
    for k in keys:
        a, b = k[:-1], k[1:]
        if (tied & ~(a <= b)).any():    # a step down (or NaN) where the earlier keys tie
            return False
        tied &= a == b
        if not tied.any():
            return True
    return True


def disk_radius_for_spacing(spacing: float) -> float:
    """Poisson-disk radius whose pick density on a plane is one per ``spacing**2``."""
    return float(spacing) / np.sqrt(DENSITY_K)


@nb.njit(cache=True)
def _hash(i, j, k, mask):
    return ((i * 73856093) ^ (j * 19349663) ^ (k * 83492791)) & mask


@nb.njit(cache=True)
def _dart_throw(pts, nrm, use_n, order, rr, lo, n_forced):
    """Sequential Poisson-disk picks in ``order``; picks hashed in cells of side rr. The
    first ``n_forced`` points of ``order`` are picked without a test (fixed picks)."""
    n = len(pts)
    size = 1
    while size < 2 * n:
        size *= 2
    mask = size - 1
    head = np.full(size, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    picked = np.zeros(n, np.bool_)
    rr2 = rr * rr
    for q in range(n):
        p = order[q]
        ci = int((pts[p, 0] - lo[0]) / rr)
        cj = int((pts[p, 1] - lo[1]) / rr)
        ck = int((pts[p, 2] - lo[2]) / rr)
        ok = True
        first = -1 if q >= n_forced else 2                 # a forced pick: no test
        for di in range(first, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    h = _hash(ci + di, cj + dj, ck + dk, mask)
                    t = head[h]
                    while t >= 0:
                        d2 = ((pts[t, 0] - pts[p, 0]) ** 2 + (pts[t, 1] - pts[p, 1]) ** 2
                              + (pts[t, 2] - pts[p, 2]) ** 2)
                        if d2 < rr2 and (not use_n or nrm[t, 0] * nrm[p, 0]
                                         + nrm[t, 1] * nrm[p, 1]
                                         + nrm[t, 2] * nrm[p, 2] > SAME_SIDE):
                            ok = False
                            break
                        t = nxt[t]
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            picked[p] = True
            h = _hash(ci, cj, ck, mask)
            nxt[p] = head[h]
            head[h] = p
    return picked


def _visit_order(pts: np.ndarray, rr: float, seed: int) -> np.ndarray:
    """The dart throw's visiting order of ``pts`` (canonical order): phase by phase (27
    phases of cells of side rr/√3, the phases' order seeded), seeded random inside a phase."""
    rng = np.random.default_rng(seed)
    ijk = np.floor((pts - pts.min(axis=0)) / (rr / np.sqrt(3.0))).astype(np.int64)
    phase = (ijk[:, 0] % 3) * 9 + (ijk[:, 1] % 3) * 3 + (ijk[:, 2] % 3)
    rank = rng.permutation(27)[phase]
    return np.lexsort((rng.permutation(len(pts)), rank))


def even_subsample(points: np.ndarray, spacing: float, seed: int = 0,
                   normals: np.ndarray | None = None) -> np.ndarray:
    """Indices of an even subset of ``points`` (N, 3): one pick per ``spacing**2`` of surface.

    Points are visited phase by phase (27 phases of cells of side rr/√3, so points of one
    phase are far apart) and in a seeded random order inside a phase; a point is picked
    unless an earlier pick lies within rr (compiled dart throwing on a hash grid). With
    ``normals``, two points conflict only when they are closer than rr *and* face the same
    side (n_i·n_j > −0.5, within 120°), so the two faces of a thin wall or slab do not
    suppress each other while a rounded edge, and the odd noisy normal of a fused surface,
    is still sampled once. The result depends on the point set, not on its order: the
    points are put in :func:`canonical_order` before the seeded draws.
    """
    pts = np.ascontiguousarray(points, dtype=float)
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64)
    canon = canonical_order(pts, normals)
    pts = pts[canon]
    rr = disk_radius_for_spacing(spacing)
    lo, order = pts.min(axis=0), _visit_order(pts, rr, seed)
    use_n = normals is not None
    nrm = np.ascontiguousarray(np.asarray(normals, float)[canon]) if use_n else np.zeros((1, 3))
    picked = _dart_throw(pts, nrm, use_n, order.astype(np.int64), float(rr), lo, 0)
    return np.sort(canon[np.flatnonzero(picked)]).astype(np.int64)


def even_extend(fixed: np.ndarray, fixed_normals: np.ndarray, points: np.ndarray,
                normals: np.ndarray, spacing: float, seed: int = 0) -> np.ndarray:
    """Indices of ``points`` that extend the even set ``fixed`` (picks of
    :func:`even_subsample` at the same ``spacing``, with normals) over ``points``: the dart
    throw of :func:`even_subsample` (same phases, seeded order and conflict rule) with the
    ``fixed`` picks placed first, so no new pick comes within rr of a fixed one on its side.
    With no ``fixed`` points the result is ``even_subsample(points, spacing, seed,
    normals)``."""
    pts = np.ascontiguousarray(points, dtype=float)
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64)
    fx = np.ascontiguousarray(fixed, dtype=float).reshape(-1, 3)
    canon = canonical_order(pts, normals)
    pts = pts[canon]
    rr = disk_radius_for_spacing(spacing)
    order = _visit_order(pts, rr, seed)
    allp = np.concatenate([fx, pts])
    nrm = np.concatenate([np.asarray(fixed_normals, float).reshape(-1, 3),
                          np.asarray(normals, float)[canon]])
    order = np.concatenate([np.arange(len(fx)), len(fx) + order]).astype(np.int64)
    picked = _dart_throw(allp, np.ascontiguousarray(nrm), True, order, float(rr),
                         allp.min(axis=0), len(fx))[len(fx):]
    return np.sort(canon[np.flatnonzero(picked)]).astype(np.int64)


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
