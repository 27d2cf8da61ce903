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
