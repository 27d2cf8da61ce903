"""Trilinear sampling of a float32 grid, compiled, and the minimum along segments.

``sample`` is ``scipy.ndimage.map_coordinates(grid, coords, order=1, mode="constant",
cval=0)`` (points outside [0, n - 1] on any axis give 0; weights and sum in float64, result
rounded to float32) without the coordinate array; ``segment_min`` samples each segment at
its own ``n[i]`` points ``a + k / (n - 1) · (b - a)`` and keeps the least value minus
``margin`` (in float32, as ``grid value - margin`` is on the arrays), so the clearance of a
long segment costs no memory.
"""

from __future__ import annotations

import numpy as np

from skyplan.geometry.jit import nb


@nb.njit(cache=True, inline="always")
def _value(g, x, y, z):
    nx, ny, nz = g.shape
    if not (0.0 <= x <= nx - 1 and 0.0 <= y <= ny - 1 and 0.0 <= z <= nz - 1):
        return np.float32(0.0)
    i = min(int(np.floor(x)), max(nx - 2, 0))
    j = min(int(np.floor(y)), max(ny - 2, 0))
    k = min(int(np.floor(z)), max(nz - 2, 0))
    tx, ty, tz = x - i, y - j, z - k
    i1, j1, k1 = min(i + 1, nx - 1), min(j + 1, ny - 1), min(k + 1, nz - 1)
    acc = 0.0
    for di in range(2):
        wx = tx if di else 1.0 - tx
        ii = i1 if di else i
        for dj in range(2):
            wy = ty if dj else 1.0 - ty
            jj = j1 if dj else j
            for dk in range(2):
                wz = tz if dk else 1.0 - tz
                kk = k1 if dk else k
                acc += wx * wy * wz * g[ii, jj, kk]
    return np.float32(acc)


@nb.njit(parallel=True, cache=True)
def _sample(g, pts, origin, vs):
    out = np.empty(len(pts), np.float32)
    for p in nb.prange(len(pts)):
        out[p] = _value(g, (pts[p, 0] - origin[0]) / vs, (pts[p, 1] - origin[1]) / vs,
                        (pts[p, 2] - origin[2]) / vs)
    return out


@nb.njit(parallel=True, cache=True)
def _segment_min(g, a, b, n, origin, vs, margin):
    out = np.empty(len(a))
    m32 = np.float32(margin)
    for s in nb.prange(len(a)):
        best = np.float32(np.inf)
        for q in range(n[s]):
            t = q / (n[s] - 1.0)
            x = (a[s, 0] + t * (b[s, 0] - a[s, 0]) - origin[0]) / vs
            y = (a[s, 1] + t * (b[s, 1] - a[s, 1]) - origin[1]) / vs
            z = (a[s, 2] + t * (b[s, 2] - a[s, 2]) - origin[2]) / vs
            c = _value(g, x, y, z) - m32
            if c < best:
                best = c
        out[s] = best
    return out


def sample(grid: np.ndarray, points: np.ndarray, origin: np.ndarray, voxel_size: float
           ) -> np.ndarray:
    """float32 trilinear value of ``grid`` (cell centres at ``origin + index · voxel_size``)
    at world ``points`` (N, 3); 0 outside the grid."""
    return _sample(np.ascontiguousarray(grid, np.float32), np.ascontiguousarray(points, float),
                   np.asarray(origin, float), float(voxel_size))


def segment_min(grid: np.ndarray, a: np.ndarray, b: np.ndarray, n: np.ndarray,
                origin: np.ndarray, voxel_size: float, margin: float) -> np.ndarray:
    """Per segment a[i] -> b[i], the least sampled value minus ``margin`` over its ``n[i]``
    (>= 2) evenly spaced samples, ends included."""
    return _segment_min(np.ascontiguousarray(grid, np.float32), np.ascontiguousarray(a, float),
                        np.ascontiguousarray(b, float), np.ascontiguousarray(n, np.int64),
                        np.asarray(origin, float), float(voxel_size), float(margin))
