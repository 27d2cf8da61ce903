"""What changed between two occupancy maps, and which views saw it (incremental replanning).

A voxel of the new map is *changed* when its occupied state differs from the old map's and
the difference is more than a tolerance: a newly occupied voxel with no occupied voxel of
the old map within ``tol`` voxels (Chebyshev), or a formerly occupied one with no occupied
voxel of the new map within ``tol``. A surface that moved by a voxel (fusion noise, a
shifted lattice) is therefore no change, while a new or removed structure thicker than the
tolerance is. Unknown → free (space explored by a new sortie) is no change of the surface;
views it affects are caught by the feasibility recheck instead.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from skyplan.formats.voxels import OCCUPIED, VoxelMap


def changed_mask(old: VoxelMap, new: VoxelMap, tol: int) -> np.ndarray:
    """Boolean mask on ``new``'s grid of the voxels whose occupancy changed (see module)."""
    if old.shape == new.shape and old.voxel_size == new.voxel_size and \
            np.array_equal(old.origin, new.origin):
        old_occ = old.state == OCCUPIED
    else:                                      # another grid: the old state at new centres
        idx = np.indices(new.shape).reshape(3, -1).T
        old_occ = (old.state_at(new.centers(idx)) == OCCUPIED).reshape(new.shape)
    new_occ = new.state == OCCUPIED
    # old occupied voxels outside the new grid are out of the new map's reach: ignored
    diff = new_occ ^ old_occ
    out = np.zeros(diff.shape, bool)
    if not diff.any():
        return out
    if tol <= 0:
        return diff
    # only the box around the differences (and 2 tol more) can change: there, the same
    # dilations :func:`dilate` makes
    box = _box(diff, 2 * tol)
    k = np.ones((3, 3, 3), bool)
    d, no = diff[box], new_occ[box]
    out[box] = d & ~np.where(no, ndimage.binary_dilation(old_occ[box], k, iterations=tol),
                             ndimage.binary_dilation(no, k, iterations=tol))
    return out


def _box(where: np.ndarray, pad: int) -> tuple[slice, ...]:
    """Slices of the bounding box of ``where``'s voxels (some must be set) grown by ``pad``
    (clipped). Found from the mask's projections, one axis at a time inside the box so far
    (the bounds of ``np.argwhere(where)`` without listing every voxel)."""
    out: list[slice] = []
    sub = where
    for ax in range(where.ndim):
        t = np.moveaxis(sub, ax, 0)
        hit = np.flatnonzero(t.reshape(t.shape[0], -1).any(axis=1))
        a, b = int(hit[0]), int(hit[-1]) + 1
        sub = np.moveaxis(t[a:b], 0, ax)
        out.append(slice(max(a - pad, 0), min(b + pad, where.shape[ax])))
    return tuple(out)


def voxels_of(mask: np.ndarray) -> np.ndarray:
    """``np.argwhere(mask)`` (C order), scanning only the bounding box of its voxels."""
    if not mask.any():
        return np.zeros((0, mask.ndim), np.int64)
    box = _box(mask, 0)
    return np.argwhere(mask[box]) + np.array([s.start for s in box])


def dilate(mask: np.ndarray, n: int, where: np.ndarray | None = None) -> np.ndarray:
    """``mask`` dilated by ``n`` voxels (Chebyshev). Exact at the voxels of ``where``
    (default ``mask``: exact everywhere) and near them; elsewhere ``mask`` as it was."""
    where = mask if where is None else where
    if n <= 0 or not where.any():
        return mask.copy()
    box = _box(where, 2 * n)
    out = mask.copy()
    out[box] = ndimage.binary_dilation(mask[box], np.ones((3, 3, 3), bool), iterations=n)
    return out


def unsettled(old: VoxelMap, new: VoxelMap, zone: np.ndarray) -> np.ndarray | None:
    """Mask on ``new``'s grid of the voxels where the surface a plan drew on ``old`` cannot
    be kept as it is: ``zone`` (the change and its band) and every voxel with a voxel of
    another state (occupied, free, unknown) within one voxel (Chebyshev). Outside it the
    two maps agree voxel for voxel over each 3 x 3 x 3 neighbourhood. None when the grids
    differ (nothing can be kept)."""
    if old.shape != new.shape or old.voxel_size != new.voxel_size or \
            not np.array_equal(old.origin, new.origin):
        return None
    out = zone.copy()
    d = _state_diff_box(old.state, new.state)
    if d is not None:
        box = tuple(slice(max(x.start - 1, 0), x.stop + 1) for x in d)   # + the dilation
        out[box] |= dilate(old.state[box] != new.state[box], 1)
    return out


def _state_diff_box(a: np.ndarray, b: np.ndarray) -> tuple[slice, ...] | None:
    """The bounding box of the voxels where ``a`` and ``b`` (same shape, uint8) differ; None
    where they agree. Compares 8 voxels at a time (uint64 words) over the whole grid."""
    fa, fb = np.ascontiguousarray(a).reshape(-1), np.ascontiguousarray(b).reshape(-1)
    n8 = len(fa) // 8 * 8
    w = np.flatnonzero(fa[:n8].view(np.uint64) != fb[:n8].view(np.uint64))
    tail = n8 + np.flatnonzero(fa[n8:] != fb[n8:])
    flat = np.concatenate([(8 * w[:, None] + np.arange(8)).reshape(-1), tail])
    flat = flat[fa[flat] != fb[flat]]
    if not len(flat):
        return None
    ijk = np.stack(np.unravel_index(flat, a.shape), axis=1)
    lo, hi = ijk.min(0), ijk.max(0) + 1
    return tuple(slice(int(x), int(y)) for x, y in zip(lo, hi, strict=True))


def points_in_or_out(mask: np.ndarray, vm: VoxelMap, points: np.ndarray) -> np.ndarray:
    """True where a point lies in a voxel of ``mask`` or outside ``vm``'s grid."""
    ijk, inside = vm.to_index(points)
    out = ~inside
    i = ijk[inside]
    out[inside] = mask[i[:, 0], i[:, 1], i[:, 2]]
    return out


def points_in(mask: np.ndarray, vm: VoxelMap, points: np.ndarray) -> np.ndarray:
    """True where a point lies in a voxel of ``mask`` (a mask on ``vm``'s grid)."""
    ijk, inside = vm.to_index(points)
    out = np.zeros(len(points), bool)
    i = ijk[inside]
    out[inside] = mask[i[:, 0], i[:, 1], i[:, 2]]
    return out
