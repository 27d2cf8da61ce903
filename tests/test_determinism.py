"""Same inputs, same outputs: two chains from `init` give byte-identical artifacts, and fuse
gives the same voxel map with 1 and 2 worker threads."""

from __future__ import annotations

import hashlib
import shutil

import numpy as np
import pytest
import yaml

from skyplan.geometry.sampling import canonical_order, even_subsample, is_sorted
from tests.util import run_cli

# the sculpture at coarse settings (a chain in well under a minute on 2 cores)
SMALL = {
    "planning": {"gsd_m": 0.002, "voxel_size_m": 0.25, "occupancy_voxel_m": 0.3,
                 "overlap_front": 0.6, "overlap_side": 0.5},
    "scanner": {"face_resolution_px": 48},
    "scan": {"spacing_m": 6.0, "ring_step_m": 5.0, "outer_rings": 1},
}
STEPS = ("scan", "fuse", "viewpoints", "assign", "route", "validate", "export-missions")


def _digests(root, skip=("manifests", "logs", "scan")) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and rel.parts[0] not in skip:
            out[str(rel)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _chain(tmp_path, name: str, threads: str = "2"):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(yaml.safe_dump({"preset": "default", **SMALL}))
    ws = tmp_path / name / "ws"  # same folder name: the flight card shows it
    run_cli("init", ws, "--scene", "sculpture", "--config", cfg, check=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OMP_NUM_THREADS", threads)
        for step in STEPS:
            run_cli(step, ws, check=True)
    return ws


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("determinism")
    return _chain(tmp, "a"), _chain(tmp, "b")


@pytest.mark.slow
def test_two_chains_from_init_are_byte_identical(chains):
    a, b = chains
    da, db = _digests(a), _digests(b)
    for must in ("voxels/surface.ply", "voxels/mesh.ply", "voxels/occupancy.npz",
                 "viewpoints.json", "viewpoints.csv", "assignment.json", "routes.json",
                 "validation.json", "missions/index.json"):
        assert must in da, must
    assert any(k.startswith("missions/") and k.endswith(".kmz") for k in da)
    assert da.keys() == db.keys()
    differ = [k for k in da if da[k] != db[k]]
    assert not differ, differ
    # the scan itself is deterministic too (frames and depth images)
    assert _digests(a / "scan", skip=()) == _digests(b / "scan", skip=())


@pytest.mark.slow
def test_fuse_is_independent_of_the_thread_count(chains, tmp_path, monkeypatch):
    a, _ = chains  # fused with 2 threads
    one = tmp_path / "one"
    shutil.copytree(a, one)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    run_cli("fuse", one, check=True)
    for f in ("surface.ply", "mesh.ply", "occupancy.npz"):
        assert (one / "voxels" / f).read_bytes() == (a / "voxels" / f).read_bytes(), f


def test_even_subsample_does_not_depend_on_point_order():
    rng = np.random.default_rng(3)
    pts = rng.random((4000, 3)) * [10.0, 10.0, 0.0]  # a 10 m x 10 m plane
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    perm = rng.permutation(len(pts))
    a = even_subsample(pts, 1.0, seed=5, normals=nrm)
    b = perm[even_subsample(pts[perm], 1.0, seed=5, normals=nrm[perm])]
    assert len(a) > 50
    assert np.array_equal(np.sort(a), np.sort(b))
    # a different seed is a different (equally even) subset
    c = even_subsample(pts, 1.0, seed=6, normals=nrm)
    assert not np.array_equal(a, c)


def test_canonical_order_matches_the_sort_on_sorted_and_tied_input():
    rng = np.random.default_rng(4)
    # few distinct values per column: many ties on x and on (x, y), some full-row ties
    pts = rng.integers(0, 4, (3000, 3)).astype(float)
    nrm = rng.integers(0, 3, (3000, 3)).astype(float)
    srt = np.lexsort([*nrm.T[::-1], *pts.T[::-1]])
    for p, n in ((pts, nrm), (pts[srt], nrm[srt]), (pts[srt], None)):
        keys = [*p.T] + ([] if n is None else [*n.T])
        assert np.array_equal(canonical_order(p, n), np.lexsort(keys[::-1]))
    assert np.array_equal(canonical_order(pts[srt], nrm[srt]), np.arange(len(pts)))
    assert not is_sorted([*pts.T])
    # one swapped pair in a sorted array, a step down on the third key only, and NaN
    q = pts[srt].copy()
    i = int(np.flatnonzero((q[1:, :2] == q[:-1, :2]).all(1) & (q[1:, 2] > q[:-1, 2]))[0])
    q[[i, i + 1]] = q[[i + 1, i]]
    assert np.array_equal(canonical_order(q), np.lexsort(q.T[::-1]))
    assert not np.array_equal(canonical_order(q), np.arange(len(q)))
    assert is_sorted([np.array([0.0, 1.0]), np.array([np.nan, 0.0])])  # x decides alone
    assert not is_sorted([np.array([1.0, 1.0]), np.array([np.nan, 0.0])])
