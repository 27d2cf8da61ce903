"""Compiled (numba) 3D grid morphology and exact Euclidean distance transform.

* :func:`distance_to_false` — exact Euclidean distance from every voxel centre to the nearest
  ``False`` voxel centre (scipy's ``distance_transform_edt`` of the mask), by the separable
  lower-envelope algorithm of Felzenszwalb & Huttenlocher (2012) on integer squared distances,
  one pass per axis, parallel over the lines of a pass. Squared distances are exact integers,
  so the result does not depend on the order or the threads.
* :func:`dilate26` / :func:`erode6` — binary dilation by the 3x3x3 cube and erosion by the
  6-neighbourhood (outside the grid is ``False``), as ``scipy.ndimage`` with those structures.
"""

from __future__ import annotations

import numpy as np

from skyplan.geometry.jit import nb


@nb.njit(cache=True)
def _envelope(f, n, out, v, z):
    """out[q] = min_p f[p] + (q - p)^2 over the finite (>= 0) f[p] (F & H's lower envelope);
    left as is where f has no finite entry."""
    k = -1
    for q in range(n):
        if f[q] < 0:
            continue
        fq = np.float64(f[q] + q * q)
        s = -np.inf
        while k >= 0:
            p = v[k]
            s = (fq - np.float64(f[p] + p * p)) / np.float64(2 * (q - p))
            if s > z[k]:
                break
            k -= 1
        k += 1
        v[k] = q
        z[k] = s if k > 0 else -np.inf
    if k < 0:
        return
    j = 0
    for q in range(n):
        while j < k and z[j + 1] < q:
            j += 1
        p = v[j]
        out[q] = f[p] + (q - p) * (q - p)


@nb.njit(parallel=True, cache=True)
def _sq_edt(mask, big):
    """Integer squared distance to the nearest False voxel (-1 = none on the lines so far)."""
    n0, n1, n2 = mask.shape
    d = np.empty(mask.shape, big.dtype)
    # axis 2: two sweeps per contiguous line
    for i in nb.prange(n0):
        for j in range(n1):
            last = -1
            for k in range(n2):
                if not mask[i, j, k]:
                    last = k
                d[i, j, k] = -1 if last < 0 else (k - last) * (k - last)
            last = -1
            for k in range(n2 - 1, -1, -1):
                if not mask[i, j, k]:
                    last = k
                if last >= 0:
                    e = (last - k) * (last - k)
                    if d[i, j, k] < 0 or e < d[i, j, k]:
                        d[i, j, k] = e
    # axis 1, then axis 0: lines gathered from a slab into contiguous buffers
    for ax in (1, 0):
        m_out = n0 if ax == 1 else n1
        n = n1 if ax == 1 else n0
        for a in nb.prange(m_out):
            f = np.empty(n, big.dtype)
            g = np.empty(n, big.dtype)
            v = np.empty(n, np.int64)
            z = np.empty(n, np.float64)
            for k in range(n2):
                for q in range(n):
                    f[q] = d[a, q, k] if ax == 1 else d[q, a, k]
                    g[q] = -1
                _envelope(f, n, g, v, z)
                for q in range(n):
                    if ax == 1:
                        d[a, q, k] = g[q]
                    else:
                        d[q, a, k] = g[q]
    return d


@nb.njit(parallel=True, cache=True)
def _scale_sqrt(d2, vs2, out):
    flat = d2.reshape(-1)
    res = out.reshape(-1)
    for i in nb.prange(flat.shape[0]):
        res[i] = np.float32(np.sqrt(np.float64(flat[i]) * vs2))


def distance_to_false(mask: np.ndarray, voxel_size: float) -> np.ndarray:
    """float32 distance (voxel_size units) from each voxel to the nearest False voxel; the
    mask must hold at least one False."""
    m = np.ascontiguousarray(mask, bool)
    big = np.int32(0) if sum(n * n for n in m.shape) < 2**31 - 1 else np.int64(0)
    d2 = _sq_edt(m, np.zeros(1, type(big)))
    # int32 squares become float32 distances in their own memory (element by element)
    out = d2.view(np.float32) if d2.dtype == np.int32 else np.empty(m.shape, np.float32)
    _scale_sqrt(d2, float(voxel_size) ** 2, out)
    return out


@nb.njit(parallel=True, cache=True)
def _dilate26(a, out):
    """The cube dilation as three 3-voxel OR passes (axis 2, 1, 0)."""
    n0, n1, n2 = a.shape
    t = np.empty_like(a)
    for i in nb.prange(n0):
        for j in range(n1):
            for k in range(n2):
                t[i, j, k] = a[i, j, k] or (k > 0 and a[i, j, k - 1]) or (
                    k < n2 - 1 and a[i, j, k + 1])
    for i in nb.prange(n0):
        for j in range(n1):
            lo, hi = max(j - 1, 0), min(j + 1, n1 - 1)
            for k in range(n2):
                out[i, j, k] = t[i, lo, k] or t[i, j, k] or t[i, hi, k]
    for i in nb.prange(n0):
        lo, hi = max(i - 1, 0), min(i + 1, n0 - 1)
        for j in range(n1):
            for k in range(n2):
                t[i, j, k] = out[lo, j, k] or out[i, j, k] or out[hi, j, k]
    out[...] = t


@nb.njit(parallel=True, cache=True)
def _erode6(a, out):
    n0, n1, n2 = a.shape
    for i in nb.prange(n0):
        for j in range(n1):
            for k in range(n2):
                out[i, j, k] = (a[i, j, k] and 0 < i < n0 - 1 and 0 < j < n1 - 1
                                and 0 < k < n2 - 1 and a[i - 1, j, k] and a[i + 1, j, k]
                                and a[i, j - 1, k] and a[i, j + 1, k] and a[i, j, k - 1]
                                and a[i, j, k + 1])


def dilate26(mask: np.ndarray) -> np.ndarray:
    """Binary dilation by the 3x3x3 cube."""
    out = np.empty(mask.shape, bool)
    _dilate26(np.ascontiguousarray(mask, bool), out)
    return out


def erode6(mask: np.ndarray) -> np.ndarray:
    """Binary erosion by the 6-neighbourhood (face neighbours), outside the grid False."""
    out = np.empty(mask.shape, bool)
    _erode6(np.ascontiguousarray(mask, bool), out)
    return out
