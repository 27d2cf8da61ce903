"""The fuse step's compiled shortcuts against what they replace: Open3D's point extraction
(weak obstacles), numpy's lexsort (canonical orders) and separate blocker / free grids
(carving)."""

from __future__ import annotations

import numpy as np
import pytest

from skyplan.formats.voxels import OCCUPIED
from skyplan.geometry.edt import dilate26
from skyplan.geometry.occupancy import OccupancyGrid
from skyplan.geometry.sampling import canonical_order
from skyplan.geometry.tsdf import WeightedTSDF, canonical_mesh, lex_order, observation_weights
from tests.synthetic_scan import Rig, box_mesh, raycaster, render_depth, ring_positions


def _rows(a: np.ndarray) -> np.ndarray:
    """The rows of ``a`` as bit patterns (so -0 and +0 differ) in lexicographic order: a
    multiset, order-free."""
    b = np.ascontiguousarray(a).view(np.uint32 if a.dtype == np.float32 else np.uint64)
    return b[np.lexsort(b.T[::-1])]


@pytest.fixture(scope="module")
def fused_tsdf():
    """A weighted TSDF of the box scene over many blocks (some blocks' neighbours absent)."""
    rig = Rig(res=48, sigma_per_z2=1e-3, seed=5)
    sc = raycaster(box_mesh())
    t = WeightedTSDF(0.1, 4.0, 8, 2000, 15.0)
    for i, pos in enumerate(ring_positions(n=5)):
        T = np.eye(4)
        T[:3, :3] = rig.rotations[i % 4]
        T[:3, 3] = pos
        z = render_depth(sc, rig.K, T, 48, 48).astype(np.float32)
        z[~np.isfinite(z)] = 0
        w = observation_weights(z, rig.K, sigma_per_z2=1e-3, noise_floor_m=0.05,
                                min_incidence=0.1)
        t.integrate(z, rig.K, T, w)
    assert t.n_blocks > 100
    return t


@pytest.mark.parametrize("threshold", [1e-6, 0.05, 0.4])
def test_weak_points_are_open3d_zero_crossings_and_voxels_behind(fused_tsdf, threshold):
    """weak_points = Open3D's extract_point_cloud positions at the threshold (bit for bit)
    plus every voxel behind a surface, as the same multiset of points."""
    t = fused_tsdf
    want = np.concatenate([t.zero_crossings(threshold), t.behind_surface(threshold)])
    got = t.weak_points(threshold)
    assert len(t.zero_crossings(threshold)) > 500
    assert got.dtype == want.dtype and got.shape == want.shape
    assert np.array_equal(_rows(got), _rows(want))


@pytest.mark.parametrize("threshold", [1e-6, 0.05, 0.4])
def test_surface_points_are_open3d_extract_point_cloud(fused_tsdf, threshold):
    """surface_points = VoxelBlockGrid.extract_point_cloud: the same float32 points and
    normals, bit for bit, as a multiset."""
    t = fused_tsdf
    pc = t.vbg.extract_point_cloud(float(threshold))
    want = np.concatenate([pc.point.positions.numpy(), pc.point.normals.numpy()], axis=1)
    pts, nrm = t.surface_points(threshold)
    got = np.concatenate([pts, nrm], axis=1)
    assert len(want) > 500 and got.dtype == want.dtype == np.float32
    assert got.shape == want.shape
    assert np.array_equal(_rows(got), _rows(want))


def test_lex_order_is_numpy_lexsort():
    """lex_order gives np.lexsort's permutation, ties (-0 = +0, NaNs equal, last) included."""
    rng = np.random.default_rng(11)
    vals = np.array([-np.inf, -1.5, -0.0, 0.0, 1e-30, 0.25, 3.0, np.inf, np.nan, -np.nan],
                    np.float32)
    for ncol in (1, 2, 3, 5, 6):
        cols = [vals[rng.integers(0, len(vals), 4000)] for _ in range(ncol)]
        assert np.array_equal(lex_order(*cols), np.lexsort(cols[::-1]))
    pts = rng.normal(size=(3000, 3)).astype(np.float32)
    pts[1000:2000] = pts[:1000]  # duplicate rows keep their order
    nrm = rng.normal(size=(3000, 3)).astype(np.float32)
    assert np.array_equal(lex_order(*pts.T, *nrm.T), canonical_order(pts, nrm))


def test_canonical_mesh_is_the_lexsorted_mesh():
    """canonical_mesh: vertices in canonical_order, rotated triangles in lexsort order."""
    import open3d as o3d

    rng = np.random.default_rng(3)
    v = rng.integers(-20, 20, (500, 3)).astype(np.float32).astype(float) * 0.05
    tri = rng.integers(0, 500, (2000, 3))
    m = canonical_mesh(o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                                 o3d.utility.Vector3iVector(tri)))
    order = canonical_order(v)
    rank = np.empty(len(v), np.int64)
    rank[order] = np.arange(len(v))
    t = rank[tri]
    t = np.take_along_axis(t, (np.argmin(t, axis=1)[:, None] + np.arange(3)) % 3, axis=1)
    t = t[np.lexsort(t.T[::-1])]
    assert np.array_equal(np.asarray(m.vertices), v[order])
    assert np.array_equal(np.asarray(m.triangles), t)


def test_carving_bits_are_separate_grids():
    """Rays with a return stop at occupied voxels, no-return rays one voxel short of them;
    each carves only its own free bit, whichever order they run in, and a voxel carved
    before it is marked occupied stays free under the mark (occupied wins in the state)."""
    rng = np.random.default_rng(2)
    n = 300
    o = np.zeros(3) + 0.3
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t1 = rng.uniform(1.0, 6.0, n)
    wall = rng.uniform(-7, 7, (400, 3))
    wall[:, 0] = 4.0
    free = {}
    for order in ((False, True), (True, False)):
        g = OccupancyGrid(np.full(3, -8.0), np.full(3, 8.0), 0.5, 1)
        g.mark_occupied(wall)
        for no_return in order:
            g.carve(o, dirs, np.zeros(n), t1, 0.25, no_return)
        free[order] = g.free, g.free_nr
        assert not (g.free & g.occupied).any() and not (g.free_nr & g.occupied).any()
        assert g.free.sum() > 100 and g.free_nr.sum() > 100
        # brute force: each ray's samples up to its first blocker (26-dilated for no-return)
        for no_return, got in ((False, g.free), (True, g.free_nr)):
            block = dilate26(g.occupied) if no_return else g.occupied
            want = np.zeros(g.shape, bool)
            for r in range(n):
                for k in range(int(np.floor(t1[r] / 0.25)) + 1):
                    p = ((o - g.origin) / 0.5 + 0.5).astype(np.float32) + np.float32(
                        k * 0.25) * (dirs[r] / 0.5).astype(np.float32)
                    i = np.clip(p.astype(np.int32), 0, np.asarray(g.shape) - 1)
                    if block[tuple(i)]:
                        break
                    want[tuple(i)] = True
            assert np.array_equal(got, want)
    assert all(np.array_equal(a, b) for a, b in zip(*free.values(), strict=True))
    g.mark_occupied(np.array([[1.0, 0.3, 0.3]]))  # on carved rays
    st = g.state()
    assert g.free[g.occupied].any() and (st[g.occupied] == OCCUPIED).all()


def test_state_is_the_set_formula():
    """state(): occupied; else free where carved by a return, or by no-returns with all 6
    face neighbours carved, not weak, inside the border shell; else unknown (numpy sets)."""
    from scipy import ndimage

    from skyplan.formats.voxels import FREE, UNKNOWN

    rng = np.random.default_rng(4)
    g = OccupancyGrid(np.zeros(3), np.array([6.0, 5.0, 4.0]), 0.25, 2)
    g.cell[...] = rng.choice(np.arange(4, dtype=np.uint8), g.shape, p=[0.2, 0.2, 0.5, 0.1])
    g.occupied[...] = rng.random(g.shape) < 0.05
    g.weak[...] = rng.random(g.shape) < 0.05
    carved = g.free | g.free_nr
    six = ndimage.generate_binary_structure(3, 1)
    eroded = ndimage.binary_erosion(carved, six, border_value=0)
    free = (g.free | (g.free_nr & eroded)) & ~g.weak
    inner = np.zeros(g.shape, bool)
    inner[2:-2, 2:-2, 2:-2] = True
    want = np.where(g.occupied, OCCUPIED, np.where(free & inner, FREE, UNKNOWN))
    got = g.state()
    assert (got == FREE).sum() > 1000 and (g.free_nr & ~g.free & eroded).sum() > 100
    assert np.array_equal(got, want)
