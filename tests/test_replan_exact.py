"""The replan's shortcuts compute exactly what the plain computations do: the fast stable
sort, the dense-grid cell lookup of near_points, change detection over the changed box,
the slabs a plan's two direction passes share, the ball queries in or out of threads,
which points or views any pair of the observations holds, and a shared rotation basis."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from skyplan.formats.voxels import FREE, OCCUPIED, VoxelMap, esdf_from_state
from skyplan.geometry import tangent
from skyplan.geometry.change import _box, changed_mask, dilate, unsettled, voxels_of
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


@pytest.mark.parametrize("seed", range(3))
def test_box_voxels_and_unsettled_equal_their_whole_grid_definitions(seed):
    rng = np.random.default_rng(seed)
    shape = (37, 29, 13)                                 # 13 957 voxels: not a multiple of 8
    m = np.zeros(shape, bool)
    m[tuple(rng.integers(0, shape, (5, 3)).T)] = True
    m[-1, -1, -1] = seed == 2                            # the last voxel (the uint64 tail)
    ijk = np.argwhere(m)
    assert np.array_equal(voxels_of(m), ijk)
    lo, hi = np.maximum(ijk.min(0) - 2, 0), np.minimum(ijk.max(0) + 3, shape)
    assert _box(m, 2) == tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    s = rng.choice(np.array([0, 1, 2], np.uint8), shape)
    t = s.copy()
    t[m] = (t[m] + 1) % 3                                # states differ exactly on m
    zone = np.zeros(shape, bool)
    zone[3:6, 4:8, 2:5] = True
    k = np.ones((3, 3, 3), bool)
    want = zone | ndimage.binary_dilation(s != t, k)
    assert np.array_equal(unsettled(_vm(s), _vm(t), zone), want)
    assert np.array_equal(unsettled(_vm(s), _vm(s), zone), zone)
    assert np.array_equal(dilate(m, 1), ndimage.binary_dilation(m, k))
    assert not voxels_of(np.zeros(shape, bool)).size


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


def test_the_threaded_and_unthreaded_ball_queries_give_the_same_directions(monkeypatch):
    rng = np.random.default_rng(6)
    a = rng.uniform(0, 2 * np.pi, 20000)
    pts = np.stack([5 * np.cos(a), 5 * np.sin(a), rng.uniform(0, 6, 20000)], 1)
    args = (1.0, 0.1, 24, 6, 5, 2.0, 25.0)
    s = pts[::211]
    few = tangent_directions(pts, s, *args)               # bins of a few: in the caller
    monkeypatch.setattr(tangent, "THREADED_QUERIES", 0)   # every query threaded
    many = tangent_directions(pts, s, *args)
    for k in ("direction", "yaw_case", "pitch_case"):
        assert np.array_equal(few[k], many[k]), k


def _viewing_scene():
    """Two blocks, the near one hiding part of the far one from 40 views on its side."""
    import tests.voxel_fixtures as vf
    from skyplan.geometry.angles import angles_from_direction
    from skyplan.geometry.sampling import sample_mesh_area
    from skyplan.geometry.visibility import raycasting_scene
    from tests.test_viewpoints import coarse_cfg

    mesh = vf.merge(vf.box((-4, -4, 0), (4, 4, 6)), vf.box((7, -2, 0), (9, 2, 4)))
    pts, _, nrm, _ = sample_mesh_area(*mesh, 6000, 3)
    rng = np.random.default_rng(8)
    ang = rng.uniform(0.6 * np.pi, 1.4 * np.pi, 40)      # all on the near block's side
    cams = np.stack([14 * np.cos(ang), 14 * np.sin(ang), rng.uniform(2, 9, 40)], 1)
    look = rng.normal(0, 1.5, (40, 3)) * [1, 1, 0.3] - cams
    look[:6] *= -1                                         # six look away from the blocks
    yaw, pitch = angles_from_direction(look)
    return cams, yaw, pitch, pts, nrm, raycasting_scene(*mesh), coarse_cfg().camera


def _any_pair(obs, n_points: int, n_views: int) -> tuple[np.ndarray, np.ndarray]:
    """Per point and per view: whether the observation pairs hold one (the plain way)."""
    by_pt, by_view = np.zeros(n_points, bool), np.zeros(n_views, bool)
    by_pt[obs.sample], by_view[obs.view] = True, True
    return by_pt, by_view


@pytest.mark.parametrize("chunk", [1 << 22, 500])
def test_any_seen_equals_the_observation_pairs(chunk):
    from skyplan.geometry.visibility import any_seen, observations

    cams, yaw, pitch, pts, nrm, scene, cam = _viewing_scene()
    far = pts[:, 0] > 6.5                                  # the far block, partly hidden
    seen = {}
    for sc, p, n in ((scene, pts, nrm), (None, pts, nrm), (scene, pts[far], nrm[far]),
                     (None, pts[far], nrm[far])):
        args = (cams, yaw, pitch, cam, p, n, 25.0, 70.0, sc, 0.1)
        by_pt, by_view = _any_pair(observations(*args, geometry=False), len(p), len(cams))
        assert np.array_equal(any_seen(*args, chunk_pairs=chunk), by_pt)
        assert np.array_equal(any_seen(*args, by_view=True, chunk_pairs=chunk), by_view)
        seen[sc is None, len(p)] = by_pt.sum(), by_view.sum()
    # the cases can fail: occlusion hides points, and views that see only hidden ones
    assert seen[False, len(pts)][0] < seen[True, len(pts)][0] < len(pts)
    assert seen[False, far.sum()][1] < seen[True, far.sum()][1] < len(cams)
    assert not any_seen(cams[:0], yaw[:0], pitch[:0], cam, pts, nrm, 18.0, 70.0, scene,
                        0.1).any()


def test_a_shared_basis_rotates_as_the_own_one():
    from skyplan.steps.viewpoints import _basis, rotate_in_cone

    u = np.random.default_rng(2).normal(size=(300, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    b = _basis(u)
    for phi in (0.0, 1.3, np.linspace(0, 6, 300)):
        assert np.array_equal(rotate_in_cone(u, 20.0, phi, b), rotate_in_cone(u, 20.0, phi))
