"""The replan's shortcuts compute exactly what the plain computations do: the fast stable
sort, the dense-grid cell lookup of near_points, change detection over the changed box,
and the slabs a plan's two direction passes share."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from skyplan.formats.voxels import FREE, OCCUPIED, VoxelMap, esdf_from_state
from skyplan.geometry import tangent
from skyplan.geometry.change import changed_mask
from skyplan.geometry.tangent import shared_slabs, stable_argsort, tangent_directions


@pytest.mark.parametrize("seed", range(4))
def test_stable_argsort_is_numpys_stable_sort(seed):
    rng = np.random.default_rng(seed)
    a = np.round(rng.normal(size=5000) * 3, 1)          # many ties
    a[rng.random(5000) < 0.05] = -0.0                    # -0.0 ties with 0.0
    a[:7] = 0.0
    assert np.array_equal(stable_argsort(a), np.argsort(a, kind="stable"))
    b = rng.normal(size=3000)                            # no ties
    assert np.array_equal(stable_argsort(b), np.argsort(b, kind="stable"))


def test_near_points_grid_lookup_equals_the_sorted_lookup(monkeypatch):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-20, 20, (20000, 3))
    q = rng.uniform(-5, 5, (40, 3))
    grid = tangent.near_points(pts, q, 1.5)
    monkeypatch.setattr(tangent, "NEAR_GRID_CELLS", 0)
    assert np.array_equal(grid, tangent.near_points(pts, q, 1.5))
    d = np.min(np.linalg.norm(pts[:, None] - q[None], axis=2), axis=1)
    assert np.isin(np.flatnonzero(d <= 1.5), grid).all()


def _vm(state):
    return VoxelMap(state=state, esdf=esdf_from_state(state, 0.5), origin=np.zeros(3),
                    voxel_size=0.5)


def _reference_changed(old, new, tol):
    """The definition, on the whole grid."""
    k = np.ones((3, 3, 3), bool)
    o, n = old.state == OCCUPIED, new.state == OCCUPIED
    if tol <= 0:
        return o ^ n
    return (n & ~o & ~ndimage.binary_dilation(o, k, iterations=tol)) | \
        (o & ~n & ~ndimage.binary_dilation(n, k, iterations=tol))


@pytest.mark.parametrize("tol", [0, 1, 2])
def test_changed_mask_over_the_box_equals_the_whole_grid_definition(tol):
    s = np.full((60, 50, 20), FREE, np.uint8)
    s[:, :, :2] = OCCUPIED
    s[10:20, 10:18, :10] = OCCUPIED
    t = s.copy()
    t[10:20, 10:18, 10] = OCCUPIED                       # the roof one voxel higher: no change
    t[40:48, 30:40, :8] = OCCUPIED                       # a new block
    t[10:14, 10:12, :10] = FREE                          # a corner removed
    old, new = _vm(s), _vm(t)
    got = changed_mask(old, new, tol)
    assert np.array_equal(got, _reference_changed(old, new, tol))
    assert got[44, 35, 4] and got[15, 15, 10] == (tol == 0)
    assert not changed_mask(old, old, tol).any()


def test_shared_slabs_give_the_directions_computed_without():
    rng = np.random.default_rng(5)
    a = rng.uniform(0, 2 * np.pi, 30000)
    z = rng.uniform(0, 6, 30000)
    pts = np.stack([6 * np.cos(a), 4 * np.sin(a), z], 1)     # an elliptic tower wall
    pts = np.concatenate([pts, np.stack([rng.uniform(-5, 5, 8000), rng.uniform(-3, 3, 8000),
                                         np.full(8000, 6.0)], 1)])    # and its roof
    args = (1.0, 0.1, 24, 6, 5, 2.0, 25.0)
    s1, s2 = pts[::97], pts[5::131]
    plain = [tangent_directions(pts, s, *args) for s in (s1, s2)]
    with shared_slabs(pts):
        shared = [tangent_directions(pts, s, *args) for s in (s1, s2)]
        assert tangent._SLABS.items                      # the second pass read them
    assert not tangent._SLABS.items and tangent._SLABS.cloud is None
    for p, q in zip(plain, shared, strict=True):
        for k in ("direction", "yaw_case", "pitch_case"):
            assert np.array_equal(p[k], q[k]), k
