"""Compiled (numba) inner loops of the viewpoint selection: frustum pairs, greedy covers.

* :func:`frustum_pairs` — every (view, point) pair in frame, within range and below the
  incidence limit, from a uniform grid over the points (two passes over the views: count,
  then fill; parallel over views). Occlusion is left to the caller (one batched ray cast).
* :func:`lazy_multicover` — the lazy ("CELF") greedy set multicover of
  :mod:`skyplan.geometry.multicover` with the heap in compiled code.
* :func:`reconstruct_greedy` — greedy maximisation of Σ_s w_s [λ min(c_s, k_s) +
  min(H, h_s)] (c_s the views of sample s, h_s its Smith et al. 2018 reconstructability)
  with exact marginal gains kept up to date incrementally (a selected view changes only the
  gains of views that share a sample with it) and a segment tree for the arg-max; then a
  removal pass that drops views whose loss keeps every k-cover and h target (optionally
  also those taking less than a tolerance of h from the samples still below target).

The pair quality q of Smith et al. 2018 (docs/algorithms.md, "Coverage and
reconstructability") is :func:`pair_quality`, one numba ufunc shared by the planner and by
`skyplan coverage`.
"""

from __future__ import annotations

import math

import numpy as np

from skyplan.geometry.jit import nb

# Smith et al. 2018, h(s): w1 = σ(α; π/16, 32), w3 = 1 − σ(α; π/4, 8)
SMITH_A1, SMITH_K1 = math.pi / 16.0, 32.0
SMITH_A3, SMITH_K3 = math.pi / 4.0, 8.0


@nb.njit(cache=True)
def _pair_q(cos_alpha, d_far, cos_theta_min, d_max):
    a = math.acos(min(1.0, max(-1.0, cos_alpha)))
    w1 = 1.0 / (1.0 + math.exp(-SMITH_K1 * (a - SMITH_A1)))
    w3 = 1.0 - 1.0 / (1.0 + math.exp(-SMITH_K3 * (a - SMITH_A3)))
    w2 = 1.0 - d_far / d_max
    return w1 * w2 * w3 * cos_theta_min


@nb.vectorize(["float64(float64, float64, float64, float64)"], cache=True)
def pair_quality(cos_alpha, d_far, cos_theta_min, d_max):
    """q = w1(α) w2(d) w3(α) cos θ of one view pair at a sample (vectorised ufunc).

    ``cos_alpha``: cosine of the angle between the two rays, ``d_far``: the larger range,
    ``cos_theta_min``: the smaller cosine of incidence, ``d_max``: range where w2 reaches 0.
    """
    return _pair_q(cos_alpha, d_far, cos_theta_min, d_max)


# --- frustum pairs ---------------------------------------------------------------------------
@nb.njit(cache=True)
def _cell_range(lo, hi, g0, cell, dims):
    a = np.empty(3, np.int64)
    b = np.empty(3, np.int64)
    for c in range(3):
        a[c] = max(0, int(math.floor((lo[c] - g0[c]) / cell)))
        b[c] = min(dims[c] - 1, int(math.floor((hi[c] - g0[c]) / cell)))
    return a, b


@nb.njit(cache=True)
def _plane_max(nx, ny, nz, c, x0, x1, y0, y1, z0, z1):
    """Largest n·(p − c) over the box [x0, x1] × [y0, y1] × [z0, z1]."""
    return (max(nx * (x0 - c[0]), nx * (x1 - c[0])) + max(ny * (y0 - c[1]), ny * (y1 - c[1]))
            + max(nz * (z0 - c[2]), nz * (z1 - c[2])))


@nb.njit(cache=True)
def _cell_outside(j, c, R, x0, x1, y0, y1, z0, z1, tx, ty, rmax, pad):
    """True when no point of the (padded) cell can pass the range, depth and image tests of
    :func:`_view_pairs`: the cell lies beyond the range, or wholly behind one of the
    frustum's planes by more than ``pad`` (so skipping it changes nothing)."""
    dx = max(x0 - c[0], 0.0, c[0] - x1)
    dy = max(y0 - c[1], 0.0, c[1] - y1)
    dz = max(z0 - c[2], 0.0, c[2] - z1)
    if dx * dx + dy * dy + dz * dz > (rmax + pad) * (rmax + pad):
        return True
    if _plane_max(R[j, 0, 2], R[j, 1, 2], R[j, 2, 2], c, x0, x1, y0, y1, z0, z1) < -pad:
        return True                                    # behind the camera
    for sgn in (-1.0, 1.0):                            # u >= 0, u < w, v >= 0, v < h
        if _plane_max(sgn * R[j, 0, 0] + tx * R[j, 0, 2], sgn * R[j, 1, 0] + tx * R[j, 1, 2],
                      sgn * R[j, 2, 0] + tx * R[j, 2, 2], c, x0, x1, y0, y1, z0, z1) < -pad:
            return True
        if _plane_max(sgn * R[j, 0, 1] + ty * R[j, 0, 2], sgn * R[j, 1, 1] + ty * R[j, 1, 2],
                      sgn * R[j, 2, 1] + ty * R[j, 2, 2], c, x0, x1, y0, y1, z0, z1) < -pad:
            return True
    return False


@nb.njit(cache=True)
def _view_pairs(j, cam, R, pts, nrm, start, order, g0, cell, dims, fx, fy, w, h, rmax,
                cos_max, out_s, write, base):
    cx, cy = 0.5 * w, 0.5 * h
    tx, ty = cx / fx, cy / fy
    c = cam[j]
    lo = c.copy()
    hi = c.copy()
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            for q in range(3):
                v = c[q] + rmax * (R[j, q, 2] + sx * tx * R[j, q, 0] + sy * ty * R[j, q, 1])
                lo[q] = min(lo[q], v)
                hi[q] = max(hi[q], v)
    a, b = _cell_range(lo, hi, g0, cell, dims)
    n = 0
    r2max = rmax * rmax
    # cells wholly outside the frustum are skipped (a point's cell may miss its coordinate
    # by rounding: the cells are padded); the pairs and their order stay those of the scan
    pad = 1e-8 * (1.0 + rmax + cell * max(dims[0], dims[1], dims[2])
                  + abs(g0[0]) + abs(g0[1]) + abs(g0[2]) + abs(c[0]) + abs(c[1]) + abs(c[2]))
    for i in range(a[0], b[0] + 1):
        x0, x1 = g0[0] + i * cell - pad, g0[0] + (i + 1) * cell + pad
        for k in range(a[1], b[1] + 1):
            y0, y1 = g0[1] + k * cell - pad, g0[1] + (k + 1) * cell + pad
            for m in range(a[2], b[2] + 1):
                z0, z1 = g0[2] + m * cell - pad, g0[2] + (m + 1) * cell + pad
                if _cell_outside(j, c, R, x0, x1, y0, y1, z0, z1, tx, ty, rmax, pad):
                    continue
                cid = (i * dims[1] + k) * dims[2] + m
                for t in range(start[cid], start[cid + 1]):
                    p = order[t]
                    v0 = pts[p, 0] - c[0]
                    v1 = pts[p, 1] - c[1]
                    v2 = pts[p, 2] - c[2]
                    r2 = v0 * v0 + v1 * v1 + v2 * v2
                    if r2 > r2max or r2 <= 0.0:
                        continue
                    zc = v0 * R[j, 0, 2] + v1 * R[j, 1, 2] + v2 * R[j, 2, 2]
                    if zc <= 1e-6:
                        continue
                    r = math.sqrt(r2)
                    ci = -(v0 * nrm[p, 0] + v1 * nrm[p, 1] + v2 * nrm[p, 2]) / r
                    if ci < cos_max:
                        continue
                    u = fx * (v0 * R[j, 0, 0] + v1 * R[j, 1, 0] + v2 * R[j, 2, 0]) / zc + cx
                    if u < 0.0 or u >= w:
                        continue
                    vv = fy * (v0 * R[j, 0, 1] + v1 * R[j, 1, 1] + v2 * R[j, 2, 1]) / zc + cy
                    if vv < 0.0 or vv >= h:
                        continue
                    if write:
                        out_s[base + n] = p
                    n += 1
    return n


@nb.njit(parallel=True, cache=True)
def _pairs_kernel(cam, R, pts, nrm, start, order, g0, cell, dims, fx, fy, w, h, rmax,
                  cos_max):
    V = len(cam)
    cnt = np.zeros(V, np.int64)
    dummy = np.zeros(1, np.int32)
    for j in nb.prange(V):
        cnt[j] = _view_pairs(j, cam, R, pts, nrm, start, order, g0, cell, dims, fx, fy, w,
                             h, rmax, cos_max, dummy, False, 0)
    off = np.zeros(V + 1, np.int64)
    for j in range(V):
        off[j + 1] = off[j] + cnt[j]
    smp = np.empty(off[V], np.int32)
    for j in nb.prange(V):
        _view_pairs(j, cam, R, pts, nrm, start, order, g0, cell, dims, fx, fy, w, h, rmax,
                    cos_max, smp, True, off[j])
    return off, smp


class PointGrid:
    """Uniform grid over points (cell lists in CSR form) for :func:`frustum_pairs`."""

    MAX_CELLS = 1 << 24

    def __init__(self, points: np.ndarray, cell: float):
        pts = np.ascontiguousarray(points, np.float64)
        self.points = pts
        lo = pts.min(axis=0) if len(pts) else np.zeros(3)
        hi = pts.max(axis=0) if len(pts) else np.zeros(3)
        ext = np.maximum(hi - lo, 1e-9)
        cell = max(float(cell), float(np.prod(ext) / self.MAX_CELLS) ** (1 / 3))
        dims = np.floor(ext / cell).astype(np.int64) + 1
        ijk = np.minimum(np.floor((pts - lo) / cell).astype(np.int64), dims - 1)
        cid = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        self.order = np.argsort(cid, kind="stable").astype(np.int64)
        self.start = np.searchsorted(cid[self.order], np.arange(int(np.prod(dims)) + 1))
        self.origin, self.cell, self.dims = lo, cell, dims


def frustum_pairs(grid: PointGrid, normals: np.ndarray, cam_pos: np.ndarray, R: np.ndarray,
                  fx: float, fy: float, width: int, height: int, max_range: float,
                  cos_max: float) -> tuple[np.ndarray, np.ndarray]:
    """CSR (offsets (V+1,), point index (P,) int32) of each view's in-frame points."""
    return _pairs_kernel(np.ascontiguousarray(cam_pos, np.float64),
                         np.ascontiguousarray(R, np.float64), grid.points,
                         np.ascontiguousarray(normals, np.float64), grid.start, grid.order,
                         grid.origin, grid.cell, grid.dims, float(fx), float(fy),
                         float(width), float(height), float(max_range), float(cos_max))


# --- lazy greedy multicover ------------------------------------------------------------------
@nb.njit(cache=True)
def _heap_less(g, j, a, b):
    return g[a] > g[b] or (g[a] == g[b] and j[a] < j[b])


@nb.njit(cache=True)
def _heap_push(g, j, n, gv, jv):
    g[n], j[n] = gv, jv
    i = n
    while i > 0:
        p = (i - 1) // 2
        if _heap_less(g, j, i, p):
            g[i], g[p] = g[p], g[i]
            j[i], j[p] = j[p], j[i]
            i = p
        else:
            break
    return n + 1


@nb.njit(cache=True)
def _heap_pop(g, j, n):
    gv, jv = g[0], j[0]
    n -= 1
    g[0], j[0] = g[n], j[n]
    i = 0
    while True:
        a, b, m = 2 * i + 1, 2 * i + 2, i
        if a < n and _heap_less(g, j, a, m):
            m = a
        if b < n and _heap_less(g, j, b, m):
            m = b
        if m == i:
            break
        g[i], g[m] = g[m], g[i]
        j[i], j[m] = j[m], j[i]
        i = m
    return gv, jv, n


@nb.njit(cache=True)
def _lazy_multicover(indptr, rows, need):
    V = len(indptr) - 1
    g = np.empty(V, np.float64)
    jj = np.empty(V, np.int64)
    n = 0
    for j in range(V):
        c = indptr[j + 1] - indptr[j]
        if c > 0:
            n = _heap_push(g, jj, n, float(c), j)
    chosen = np.empty(V, np.int64)
    nc = 0
    while n > 0:
        gv, j, n = _heap_pop(g, jj, n)
        true = 0
        for t in range(indptr[j], indptr[j + 1]):
            if need[rows[t]] > 0:
                true += 1
        if true == 0:
            continue
        if n > 0 and g[0] > true:
            n = _heap_push(g, jj, n, float(true), j)
            continue
        chosen[nc] = j
        nc += 1
        for t in range(indptr[j], indptr[j + 1]):
            need[rows[t]] -= 1
    return chosen[:nc]


@nb.njit(cache=True)
def _prune_multicover(indptr, rows, sel, demand, n_samples):
    have = np.zeros(n_samples, np.int64)
    for j in sel:
        for t in range(indptr[j], indptr[j + 1]):
            have[rows[t]] += 1
    keep = np.ones(len(sel), np.bool_)
    for q in range(len(sel) - 1, -1, -1):
        j = sel[q]
        ok = True
        for t in range(indptr[j], indptr[j + 1]):
            if have[rows[t]] - 1 < demand[rows[t]]:
                ok = False
                break
        if ok:
            for t in range(indptr[j], indptr[j + 1]):
                have[rows[t]] -= 1
            keep[q] = False
    return sel[keep]


def lazy_multicover(indptr: np.ndarray, rows: np.ndarray, demand: np.ndarray,
                    prune: bool = True) -> np.ndarray:
    """Greedy multicover on a CSC incidence (view j covers ``rows[indptr[j]:indptr[j+1]]``,
    no duplicates); selected views in pick order, pruned latest-first when ``prune``."""
    need = np.asarray(demand, np.int64).copy()
    sel = _lazy_multicover(indptr.astype(np.int64), rows.astype(np.int64), need)
    if prune and len(sel):
        sel = _prune_multicover(indptr.astype(np.int64), rows.astype(np.int64), sel,
                                np.asarray(demand, np.int64), len(demand))
    return sel


# --- reconstructability greedy ---------------------------------------------------------------
@nb.njit(cache=True)
def _seg_update(tv, ti, size, j, g):
    i = size + j
    tv[i] = g
    i //= 2
    while i >= 1:
        a, b = 2 * i, 2 * i + 1
        if tv[b] > tv[a]:
            tv[i], ti[i] = tv[b], ti[b]
        else:
            tv[i], ti[i] = tv[a], ti[a]
        i //= 2


@nb.njit(cache=True)
def _q(o1, o2, cam, view, smp, pts, nrm, d_max):
    s = smp[o1]
    a, b = view[o1], view[o2]
    ax, ay, az = cam[a, 0] - pts[s, 0], cam[a, 1] - pts[s, 1], cam[a, 2] - pts[s, 2]
    bx, by, bz = cam[b, 0] - pts[s, 0], cam[b, 1] - pts[s, 1], cam[b, 2] - pts[s, 2]
    ra = math.sqrt(ax * ax + ay * ay + az * az)
    rb = math.sqrt(bx * bx + by * by + bz * bz)
    ca = (ax * nrm[s, 0] + ay * nrm[s, 1] + az * nrm[s, 2]) / ra
    cb = (bx * nrm[s, 0] + by * nrm[s, 1] + bz * nrm[s, 2]) / rb
    if max(ra, rb) >= d_max:
        return 0.0
    return _pair_q((ax * bx + ay * by + az * bz) / (ra * rb), max(ra, rb), min(ca, cb), d_max)


@nb.njit(cache=True)
def _term(o, cnt, hh, acc, smp, dem, wgt, lam, H):
    s = smp[o]
    t = 0.0
    if cnt[s] < dem[s]:
        t += lam
    r = H - hh[s]
    if r > 0.0:
        t += min(r, acc[o])
    return wgt[s] * t


@nb.njit(cache=True)
def _apply(v, sign, voff, sptr, sobs, view, smp, cam, pts, nrm, d_max, cnt, hh, acc, gain,
           chosen, dem, wgt, lam, H, stamp, touched, nt, tick):
    """Add (sign=+1) or remove (-1) view v; keep h, counts, unchosen gains and the acc of
    chosen views exact. At a *saturated* point (c ≥ k_s and h ≥ H: every unchosen term is 0
    and stays 0, since the greedy only adds and the removal keeps saturated points
    saturated) the acc of unchosen views is not maintained; it is recomputed from the chosen
    views when one of them is picked there."""
    for ov in range(voff[v], voff[v + 1]):
        s = smp[ov]
        sat = cnt[s] >= dem[s] and hh[s] >= H
        if sat and sign > 0:
            a = 0.0
            for t in range(sptr[s], sptr[s + 1]):
                o = sobs[t]
                if chosen[view[o]] and view[o] != v:
                    a += _q(o, ov, cam, view, smp, pts, nrm, d_max)
            acc[ov] = a
        if not sat:
            for t in range(sptr[s], sptr[s + 1]):
                o = sobs[t]
                u = view[o]
                if not chosen[u] and u != v:
                    gain[u] -= _term(o, cnt, hh, acc, smp, dem, wgt, lam, H)
        hh[s] += sign * acc[ov]
        cnt[s] += sign
        for t in range(sptr[s], sptr[s + 1]):
            o = sobs[t]
            u = view[o]
            if u == v or (sat and not chosen[u]):
                continue
            acc[o] += sign * _q(o, ov, cam, view, smp, pts, nrm, d_max)
            if not chosen[u]:
                gain[u] += _term(o, cnt, hh, acc, smp, dem, wgt, lam, H)
                if stamp[u] != tick:
                    stamp[u] = tick
                    touched[nt] = u
                    nt += 1
    return nt


@nb.njit(cache=True)
def _removal_cost(v, voff, smp, cnt, hh, acc, dem, wgt, h_keep):
    """h taken from samples below ``h_keep`` if view v goes; -1 when v is needed (a k-cover
    or a sample at or above ``h_keep`` would drop below it)."""
    loss = 0.0
    for ov in range(voff[v], voff[v + 1]):
        s = smp[ov]
        if cnt[s] - 1 < dem[s]:
            return -1.0
        if hh[s] >= h_keep:
            if hh[s] - acc[ov] < h_keep:
                return -1.0
        else:
            loss += wgt[s] * acc[ov]
    return loss


@nb.njit(cache=True)
def _reconstruct_greedy(voff, view, smp, sptr, sobs, cam, pts, nrm, d_max, dem, wgt, lam, H,
                        min_gain, max_views, prune, fixed, h_keep, tol):
    V = len(voff) - 1
    S = len(sptr) - 1
    cnt = np.zeros(S, np.int64)
    hh = np.zeros(S, np.float64)
    acc = np.zeros(len(view), np.float64)
    gain = np.zeros(V, np.float64)
    chosen = np.zeros(V, np.bool_)
    for v in range(V):
        for o in range(voff[v], voff[v + 1]):
            gain[v] += _term(o, cnt, hh, acc, smp, dem, wgt, lam, H)
    size = 1
    while size < V:
        size *= 2
    tv = np.full(2 * size, -np.inf)
    ti = np.zeros(2 * size, np.int64)
    for v in range(V):
        tv[size + v] = gain[v]
        ti[size + v] = v
    for i in range(size, 2 * size):
        ti[i] = i - size
    for i in range(size - 1, 0, -1):
        a, b = 2 * i, 2 * i + 1
        if tv[b] > tv[a]:
            tv[i], ti[i] = tv[b], ti[b]
        else:
            tv[i], ti[i] = tv[a], ti[a]
    order = np.empty(V, np.int64)
    n = 0
    stamp = np.full(V, -1, np.int64)
    touched = np.empty(V, np.int64)
    n_fixed = len(fixed)
    while n < n_fixed or (n < max_views and tv[1] >= min_gain and tv[1] > 0.0):
        v = fixed[n] if n < n_fixed else ti[1]
        chosen[v] = True
        _seg_update(tv, ti, size, v, -np.inf)
        order[n] = v
        nt = _apply(v, 1, voff, sptr, sobs, view, smp, cam, pts, nrm, d_max, cnt, hh, acc,
                    gain, chosen, dem, wgt, lam, H, stamp, touched, 0, n)
        for t in range(nt):
            u = touched[t]
            _seg_update(tv, ti, size, u, gain[u])
        n += 1
    order = order[:n]
    removed = np.zeros(n, np.bool_)
    if prune and n > n_fixed:
        # drop views whose loss keeps every k-cover and every sample at >= h_keep there,
        # and takes at most tol of h from the samples below h_keep (tol 0: nothing);
        # tried latest pick first (tol 0) or cheapest first (tol > 0); fixed views stay
        qs = np.arange(n - 1, n_fixed - 1, -1)
        if tol > 0.0:
            cost = np.empty(len(qs), np.float64)
            for t in range(len(qs)):
                c = _removal_cost(order[qs[t]], voff, smp, cnt, hh, acc, dem, wgt, h_keep)
                cost[t] = np.inf if c < 0.0 else c
            qs = qs[np.argsort(cost, kind="mergesort")]
        for q in qs:
            v = order[q]
            c = _removal_cost(v, voff, smp, cnt, hh, acc, dem, wgt, h_keep)
            if c < 0.0 or c > tol + 1e-12:
                continue
            chosen[v] = False
            removed[q] = True
            _apply(v, -1, voff, sptr, sobs, view, smp, cam, pts, nrm, d_max, cnt, hh,
                   acc, gain, chosen, dem, wgt, lam, H, stamp, touched, 0, n + q)
    return order[~removed], cnt, hh, n


def reconstruct_greedy(voff: np.ndarray, smp: np.ndarray, cam_pos: np.ndarray,
                       points: np.ndarray, normals: np.ndarray, d_max: float,
                       demand: np.ndarray, weight: np.ndarray, coverage_weight: float,
                       h_target: float, min_gain: float, max_views: int | None = None,
                       prune: bool = True, fixed: np.ndarray | None = None,
                       h_keep: float | None = None, removal_tolerance: float = 0.0,
                       info: dict | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Views (pick order) maximising Σ_s w_s [λ min(c_s, demand_s) + min(H, h_s)].

    ``voff``/``smp``: CSR of each candidate view's observed points (occlusion already
    removed). ``fixed`` views (an incremental replan's kept ones) are chosen first and never
    pruned. Picks stop when the best marginal gain drops below ``min_gain``. The removal
    pass (``prune``) then drops views whose loss keeps every k-cover and every sample at or
    above ``h_keep`` (default ``h_target``) there, and takes at most ``removal_tolerance``
    of h, summed, from the samples below it. Returns the selected views, and each point's
    view count and predicted h(s); ``info`` receives the picks before the removal.
    """
    V, S = len(voff) - 1, len(points)
    view = np.repeat(np.arange(V, dtype=np.int32), np.diff(voff))
    smp = np.asarray(smp, np.int32)
    sobs = np.argsort(smp, kind="stable").astype(np.int64)
    sptr = np.searchsorted(smp[sobs], np.arange(S + 1)).astype(np.int64)
    sel, cnt, hh, picked = _reconstruct_greedy(
        voff.astype(np.int64), view, smp, sptr, sobs, np.ascontiguousarray(cam_pos, float),
        np.ascontiguousarray(points, float), np.ascontiguousarray(normals, float),
        float(d_max), np.asarray(demand, np.int64), np.asarray(weight, float),
        float(coverage_weight), float(h_target), float(min_gain),
        int(V if max_views is None else max_views), bool(prune),
        np.zeros(0, np.int64) if fixed is None else np.asarray(fixed, np.int64),
        float(h_target if h_keep is None else h_keep), float(removal_tolerance))
    if info is not None:
        info["greedy_picks"] = int(picked)
        info["removed_views"] = int(picked - len(sel))
    return sel, cnt, hh
