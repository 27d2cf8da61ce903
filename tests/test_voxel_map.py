import numpy as np
import pytest

from skyplan.formats.voxels import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    VoxelMap,
    esdf_from_state,
    read_voxel_map,
    write_voxel_map,
)


def _box_map(vs=0.2):
    state = np.full((50, 50, 30), FREE, np.uint8)
    state[[0, -1], :, :] = UNKNOWN
    state[:, [0, -1], :] = UNKNOWN
    state[:, :, [0, -1]] = UNKNOWN
    state[20:30, 20:30, 0:15] = OCCUPIED
    return VoxelMap(state, esdf_from_state(state, vs), np.zeros(3), vs)


def test_esdf_matches_brute_force():
    vm = _box_map()
    idx = np.argwhere(vm.state != FREE)
    rng = np.random.default_rng(1)
    probe = rng.integers(0, [50, 50, 30], size=(200, 3))
    brute = np.sqrt(((probe[:, None] - idx[None]) ** 2).sum(-1)).min(1) * vm.voxel_size
    assert np.allclose(vm.esdf[probe[:, 0], probe[:, 1], probe[:, 2]], brute, atol=1e-5)


def test_queries_and_roundtrip(tmp_path):
    vm = _box_map()
    assert vm.state_at(np.array([[5.0, 5.0, 1.0]]))[0] == OCCUPIED
    assert vm.state_at(np.array([[100.0, 0, 0]]))[0] == UNKNOWN
    # a segment through the block has no clearance; one beside it keeps ~1 m
    assert vm.segment_clearance([[1.0, 5, 1.0]], [[9.0, 5, 1.0]])[0] < 0
    c = vm.segment_clearance([[2.0, 2.9, 2.0]], [[8.0, 2.9, 2.0]])[0]
    assert c == pytest.approx(1.1 - np.sqrt(3) / 2 * 0.2, abs=0.05)
    write_voxel_map(tmp_path / "o.npz", vm)
    back = read_voxel_map(tmp_path / "o.npz")
    assert np.array_equal(back.state, vm.state) and back.voxel_size == vm.voxel_size


def test_segment_clearance_is_per_segment():
    """A batch of short and long segments gives each segment the minimum of its own dense
    samples, as if it were checked alone."""
    vm = _box_map()
    rng = np.random.default_rng(3)
    a = rng.random((300, 3)) * [10.0, 10.0, 6.0]
    length = np.where(rng.random(300) < 0.05, 12.0, rng.random(300) * 1.5)
    d = rng.normal(size=(300, 3))
    b = a + length[:, None] * d / np.linalg.norm(d, axis=1)[:, None]
    b[::50] = a[::50]                                        # zero-length segments too
    step = 0.05
    n = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int) + 1)
    alone = np.array([vm.clearance(a[i] + (np.arange(n[i]) / (n[i] - 1.0))[:, None]
                                   * (b[i] - a[i])).min() for i in range(len(a))])
    assert np.array_equal(vm.segment_clearance(a, b, step), alone)
    assert vm.segment_clearance(a[:0], b[:0], step).shape == (0,)


def test_trilinear_sample_is_scipys_map_coordinates():
    from scipy import ndimage

    from skyplan.geometry.trilinear import sample

    rng = np.random.default_rng(5)
    grid = rng.random((7, 5, 4)).astype(np.float32) * 10
    origin, vs = np.array([1.0, -2.0, 0.5]), 0.3
    idx = rng.uniform(-1.5, 8.0, size=(20000, 3))                 # inside, edges and outside
    idx[:300] = np.round(idx[:300])                               # on grid nodes and faces
    idx[300:310] = [[6, 4, 3]] * 10                               # the far corner
    ref = ndimage.map_coordinates(grid, idx.T, order=1, mode="constant", cval=0.0)
    got = sample(grid, origin + idx * vs, origin, vs)
    assert got.dtype == np.float32
    assert np.array_equal(got, sample(grid, origin + idx * vs, origin, vs))
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-6)
    assert np.mean(got == ref) > 0.999


def test_occupancy_file_is_numpys_npz_and_repeatable(tmp_path):
    """occupancy.npz reads back with np.load exactly, its members deflated, and the same map
    written twice (seconds apart) gives the same bytes."""
    import time
    import zipfile

    vm = _box_map()
    write_voxel_map(tmp_path / "a.npz", vm)
    time.sleep(2.1)  # zip member times have 2 s resolution: they must not be the clock's
    write_voxel_map(tmp_path / "b.npz", vm)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with zipfile.ZipFile(tmp_path / "a.npz") as z:
        assert sorted(z.namelist()) == ["esdf.npy", "origin.npy", "state.npy",
                                        "voxel_size.npy"]
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist())
    with np.load(tmp_path / "a.npz") as z:
        assert np.array_equal(z["state"], vm.state) and z["state"].dtype == np.uint8
        assert np.array_equal(z["esdf"], vm.esdf) and z["esdf"].dtype == np.float32
        assert np.array_equal(z["origin"], vm.origin) and float(z["voxel_size"]) == 0.2


def test_map_reread_is_kept_until_the_file_changes(tmp_path, monkeypatch):
    """A map read again (same file, unchanged, old enough) is the kept one, read-only; a
    rewritten file is read anew."""
    import time

    from skyplan import fileio
    from skyplan.formats import voxels

    vm = _box_map()
    p = tmp_path / "o.npz"
    write_voxel_map(p, vm)
    assert read_voxel_map(p) is not read_voxel_map(p)  # just written: not kept
    real = time.time_ns
    monkeypatch.setattr(time, "time_ns", lambda: real() + 10 * fileio.RACY_NS)
    a, b = read_voxel_map(p), read_voxel_map(p)
    assert a is b and not a.esdf.flags.writeable and np.array_equal(a.state, vm.state)
    vm.state[25, 25, 25] = OCCUPIED
    write_voxel_map(p, VoxelMap(vm.state, esdf_from_state(vm.state, 0.2), vm.origin, 0.2))
    c = read_voxel_map(p)
    assert c is not a and c.state[25, 25, 25] == OCCUPIED and a.state[25, 25, 25] == FREE
    voxels._LAST.clear()
