"""`skyplan fuse` on frames ray-cast from an analytic box scene (tests/synthetic_scan.py)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import open3d.core as o3c
import pytest
import yaml
from scipy.spatial import cKDTree

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN, read_voxel_map
from skyplan.geometry.tsdf import WeightedTSDF, incidence_cosine, observation_weights
from skyplan.manifest import is_fresh
from skyplan.steps import fuse, init
from skyplan.workspace import Workspace, file_digest
from tests.synthetic_scan import (
    Rig,
    box_mesh,
    inside_solids,
    raycaster,
    ring_positions,
    visible_samples,
    write_scan,
)
from tests.util import run_cli

VOXEL = 0.1
OCC = 0.25
SETTINGS = {
    "planning": {"voxel_size_m": VOXEL, "occupancy_voxel_m": OCC, "truncation_voxels": 4.0},
    "fuse": {"no_return_carve_m": 8.0},
}
# the scanner's default stereo model: sigma_z = z^2 sigma_d / (f b)
K_SIGMA = SkyplanConfig().scanner.disparity_sigma_px / (
    SkyplanConfig().scanner.stereo_focal_px * SkyplanConfig().scanner.baseline_m)
RIG = Rig(res=64, sigma_per_z2=K_SIGMA, dropout=0.02, seed=3)


def make_ws(root, settings=SETTINGS):
    cfg_file = root.parent / f"{root.name}.yaml"
    cfg_file.write_text(yaml.safe_dump(settings))
    init.run(root, cfg_file)
    return Workspace(root)


@pytest.fixture(scope="module")
def fused(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuse") / "ws"
    ws = make_ws(root)
    mesh = box_mesh()
    scan = write_scan(ws.scan_dir, mesh, ring_positions(), RIG)
    proc = run_cli("fuse", ws.root, check=True)
    return ws, mesh, scan, proc


def _gt_distance(mesh, pts):
    return raycaster(mesh).compute_distance(o3c.Tensor(np.asarray(pts, np.float32))).numpy()


def test_fused_mesh_matches_ground_truth(fused):
    ws, mesh, scan, proc = fused
    assert "fused 120 frames" in proc.stderr and "unknown" in proc.stderr
    fm = o3d.io.read_triangle_mesh(str(ws.voxel_mesh))
    assert len(fm.triangles) > 1000
    o3d.utility.random.seed(1)
    fpts = np.asarray(fm.sample_points_uniformly(30000).points)
    gpts, seen = visible_samples(mesh, scan, 30000, max_range=6.0)
    assert seen.mean() > 0.1
    d_fg = _gt_distance(mesh, fpts)  # point-to-surface distances, both ways
    d_gf = _gt_distance(fm, gpts[seen])
    chamfer = 0.5 * (d_fg.mean() + d_gf.mean())
    assert chamfer <= 1.5 * VOXEL, chamfer
    completeness = np.mean(d_gf <= 1.5 * VOXEL)
    assert completeness >= 0.95, completeness


def test_surface_normals_point_outward(fused):
    ws, mesh, _, _ = fused
    pc = o3d.io.read_point_cloud(str(ws.surface))
    pts, nrm = np.asarray(pc.points), np.asarray(pc.normals)
    assert len(pts) > 1000 and np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-3)
    # the TSDF is positive outside: a step along the normal leaves the solid
    gm = o3d.geometry.TriangleMesh(mesh)
    sc = raycaster(gm)
    d = _gt_distance(mesh, pts)
    near = d < 0.05
    out = sc.compute_occupancy(o3c.Tensor((pts + 0.15 * nrm)[near].astype(np.float32))).numpy()
    inn = sc.compute_occupancy(o3c.Tensor((pts - 0.15 * nrm)[near].astype(np.float32))).numpy()
    assert np.mean(out == 0) > 0.97 and np.mean(inn == 1) > 0.9
    # mesh triangles are wound outward too
    fm = o3d.io.read_triangle_mesh(str(ws.voxel_mesh))
    fm.compute_triangle_normals()
    c = np.asarray(fm.vertices)[np.asarray(fm.triangles)].mean(axis=1)
    tn = np.asarray(fm.triangle_normals)
    sel = _gt_distance(mesh, c) < 0.05
    occ = sc.compute_occupancy(o3c.Tensor((c + 0.15 * tn)[sel].astype(np.float32))).numpy()
    assert np.mean(occ == 0) > 0.97


def test_inside_solids_never_free(fused):
    ws, mesh, _, _ = fused
    vm = read_voxel_map(ws.occupancy)
    lo, hi = vm.bounds
    rng = np.random.default_rng(0)
    p = rng.uniform(lo, hi, size=(400_000, 3))
    p = p[inside_solids(p)]
    assert len(p) > 2000
    st = vm.state_at(p)
    assert not np.any(st == FREE), p[st == FREE][:5]
    # deep inside stays unknown (never observed)
    deep = inside_solids(p, margin=2 * OCC)
    assert np.all(st[deep] == UNKNOWN)


def test_free_space_along_scan_path(fused):
    ws, mesh, _, _ = fused
    vm = read_voxel_map(ws.occupancy)
    rng = np.random.default_rng(1)
    pos = ring_positions()
    q = pos[rng.integers(0, len(pos), 20000)] + rng.uniform(-1, 1, size=(20000, 3))
    outside = raycaster(mesh).compute_occupancy(o3c.Tensor(q.astype(np.float32))).numpy() == 0
    far = _gt_distance(mesh, q) >= 2 * OCC
    probe = q[outside & far]
    assert len(probe) > 10000
    st = vm.state_at(probe)
    assert np.all(st == FREE), (probe[st != FREE][:5], np.mean(st == FREE))
    # the camera positions themselves are free, and the occupied voxels hug the surface
    assert np.all(vm.state_at(pos) == FREE)
    occ = vm.centers(np.argwhere(vm.state == OCCUPIED))
    assert np.percentile(_gt_distance(mesh, occ), 99) <= OCC


def test_distance_field_matches_brute_force(fused):
    ws, _, _, _ = fused
    vm = read_voxel_map(ws.occupancy)
    blocked = vm.centers(np.argwhere(vm.state != FREE))
    rng = np.random.default_rng(2)
    free_idx = np.argwhere(vm.state == FREE)
    probe = free_idx[rng.integers(0, len(free_idx), 3000)]
    brute = cKDTree(blocked).query(vm.centers(probe))[0]
    esdf = vm.esdf[probe[:, 0], probe[:, 1], probe[:, 2]]
    assert np.all(np.abs(esdf - brute) <= vm.voxel_size)
    assert np.all(vm.esdf[vm.state != FREE] == 0)
    # unknown border all round
    s = vm.state
    for face in (s[0], s[-1], s[:, 0], s[:, -1], s[:, :, 0], s[:, :, -1]):
        assert np.all(face == UNKNOWN)


def test_outputs_and_manifest(fused):
    ws, _, _, _ = fused
    man = json.loads(ws.manifest_path("fuse").read_text())
    assert set(man["outputs"]) == {"voxels/tsdf.npz", "voxels/surface.ply", "voxels/mesh.ply",
                                   "voxels/occupancy.npz"}
    assert "scan" in man["inputs"] and man["summary"]["frames"] == 120
    vbg = o3d.t.geometry.VoxelBlockGrid.load(str(ws.tsdf))
    assert vbg.hashmap().size() == man["summary"]["tsdf_blocks"]
    assert is_fresh(ws, "fuse", ws.load_config())


# weights and the weighted kernel --------------------------------------------------------
def _plane_depth(z, res=32):
    return np.full((res, res), z, np.float32)


def test_weights_fall_with_depth_and_incidence():
    K = Rig(res=32).K
    kw = dict(sigma_per_z2=0.01, noise_floor_m=0.05, min_incidence=0.1, window=3)
    near = observation_weights(_plane_depth(2.0), K, **kw)[16, 16]
    far = observation_weights(_plane_depth(6.0), K, **kw)[16, 16]
    assert 0 < far < near <= 1
    # a plane tilted 50 degrees about the camera's x axis (normal n): cos = |n.r| / |r|
    ang = np.radians(50)
    n = np.array([0.0, np.sin(ang), -np.cos(ang)])
    yv = (np.arange(32)[:, None] + 0.5 - K[1, 2]) / K[1, 1]  # pixel centres
    xv = (np.arange(32)[None, :] + 0.5 - K[0, 2]) / K[0, 0]
    z = -3.0 * np.cos(ang) / (n[1] * yv + n[2]) * np.ones((1, 32))
    cos = incidence_cosine(z.astype(np.float32), K, 3)
    r = np.stack([np.broadcast_to(xv, (32, 32)), np.broadcast_to(yv, (32, 32)),
                  np.ones((32, 32))], -1)
    expect = np.abs(r @ n) / np.linalg.norm(r, axis=-1)
    ok = expect > 0.2  # box smoothing of 1/(a + b y) depth bends the most grazing rows
    ok[:3] = ok[-3:] = False  # and the one-sided windows at the image border
    ok[:, :3] = ok[:, -3:] = False
    assert np.allclose(cos[ok], expect[ok], atol=0.02)
    exact = incidence_cosine(z.astype(np.float32), K, 1)  # no smoothing: exact on a plane
    assert np.allclose(exact[expect > 0.2], expect[expect > 0.2], atol=0.01)
    assert 0.55 < cos[16, 16] < 0.7
    assert incidence_cosine(_plane_depth(3.0), K, 3)[16, 16] == pytest.approx(1.0, abs=1e-3)


def test_weighted_kernel_fuses_weighted_average():
    """Two frames of one plane: the fused surface sits at the weight-averaged depth."""
    K = Rig(res=32).K
    T = np.eye(4)
    t = WeightedTSDF(0.05, 4.0, 8, 1000, 10.0)
    t.integrate(_plane_depth(2.00), K, T, np.full((32, 32), 1.0, np.float32))
    t.integrate(_plane_depth(2.08), K, T, np.full((32, 32), 3.0, np.float32))
    pts, nrm = t.surface(0.5)
    centre = pts[(np.abs(pts[:, 0]) < 0.3) & (np.abs(pts[:, 1]) < 0.3)]
    assert np.median(centre[:, 2]) == pytest.approx(2.06, abs=0.005)
    assert np.median(nrm[:, 2]) < -0.99  # towards the camera = free side
    u = WeightedTSDF(0.05, 4.0, 8, 1000, 10.0)
    u.integrate(_plane_depth(2.00), K, T, None)
    u.integrate(_plane_depth(2.08), K, T, None)
    pu, _ = u.surface(0.5)
    cu = pu[(np.abs(pu[:, 0]) < 0.3) & (np.abs(pu[:, 1]) < 0.3)]
    assert np.median(cu[:, 2]) == pytest.approx(2.04, abs=0.01)


# bad input ------------------------------------------------------------------------------
SMALL = {
    "planning": {"voxel_size_m": 0.2, "occupancy_voxel_m": 0.5},
    "fuse": {"no_return_carve_m": 4.0},
}


@pytest.fixture(scope="module")
def small_ws(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuse_bad") / "ws"
    ws = make_ws(root, SMALL)
    write_scan(ws.scan_dir, box_mesh(), np.array([[5.0, 0.0, 2.0]]), Rig(res=32))
    run_cli("fuse", ws.root, check=True)
    return ws


def _edit_frames(ws, fn):
    data = json.loads(ws.scan_frames.read_text())
    fn(data)
    ws.scan_frames.write_text(json.dumps(data))


def _zero_depth(ws):
    from skyplan.formats.scan import write_depth_png
    for p in (ws.scan_dir / "depth").glob("*.png"):
        write_depth_png(p, np.zeros((32, 32)))


def _far_depth(ws):
    data = json.loads(ws.scan_frames.read_text())
    data["depth_scale"] = 1.0  # millimetre PNGs read as metres: every depth beyond range
    ws.scan_frames.write_text(json.dumps(data))


BAD = {
    "missing depth file": (lambda ws: (ws.scan_dir / "depth" / "000002.png").unlink(),
                           "000002.png"),
    "unreadable depth file": (lambda ws: (ws.scan_dir / "depth" / "000001.png")
                              .write_bytes(b"not a png"), "unreadable depth image for frame 1"),
    "non-finite pose": (lambda ws: _edit_frames(
        ws, lambda d: d["frames"][3]["world_T_cam"][0].__setitem__(3, float("nan"))),
        "frame 3"),
    "non-rigid pose": (lambda ws: _edit_frames(
        ws, lambda d: d["frames"][4]["world_T_cam"][0].__setitem__(0, 2.0)), "not rigid"),
    "intrinsics off the image": (lambda ws: _edit_frames(
        ws, lambda d: d["frames"][0]["K"][0].__setitem__(2, 100.0)), "intrinsics"),
    "image size mismatch": (lambda ws: _edit_frames(
        ws, lambda d: d["frames"][5].update(width=40)), "frame 5"),
    "wrong depth scale": (_far_depth, "beyond the"),
    "no valid pixels": (_zero_depth, "no frame has a valid depth pixel"),
}


CLI_CASES = ("missing depth file", "wrong depth scale", "non-rigid pose")


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_leaves_outputs(small_ws, tmp_path, case):
    ws = Workspace(tmp_path / "ws")
    shutil.copytree(small_ws.root, ws.root)
    before = {p.name: file_digest(p) for p in ws.voxels_dir.iterdir()}
    manifest = ws.manifest_path("fuse").read_bytes()
    breaker, needle = BAD[case]
    breaker(ws)
    if case in CLI_CASES:  # through the CLI: one line on stderr, non-zero exit
        proc = run_cli("fuse", ws.root)
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], lines
    else:
        with pytest.raises(InputError) as err:
            fuse.run(ws, progress=False)
        assert needle in str(err.value) and "\n" not in str(err.value), str(err.value)
    after = {p.name: file_digest(p) for p in ws.voxels_dir.iterdir()}
    assert after == before and ws.manifest_path("fuse").read_bytes() == manifest
    assert not [p for p in ws.root.rglob(".*tmp*")]


def test_missing_scan_is_one_line(tmp_path):
    ws = make_ws(tmp_path / "ws", SMALL)
    proc = run_cli("fuse", ws.root)
    assert proc.returncode == 2 and "scan" in proc.stderr and "skyplan scan" in proc.stderr
    assert not ws.voxels_dir.exists()


def test_config_fields_validated():
    with pytest.raises(ValueError):
        SkyplanConfig.model_validate({"fuse": {"carve_stride_px": 0}})
    with pytest.raises(ValueError):
        SkyplanConfig.model_validate({"fuse": {"weighting": "magic"}})


def test_unit_weight_kernel_matches_open3d_integrate():
    """With weights 1 the custom kernel is Open3D's own integration (same pixel convention)."""
    mesh = box_mesh()
    rig = Rig(res=48)
    from tests.synthetic_scan import render_depth
    T = np.eye(4)
    T[:3, :3] = rig.rotations[1]
    T[:3, 3] = ring_positions(n=4)[3]
    z = render_depth(raycaster(mesh), rig.K, T, 48, 48).astype(np.float32)
    z[~np.isfinite(z)] = 0
    grids = []
    for weight in (None, np.ones_like(z)):
        t = WeightedTSDF(0.1, 4.0, 8, 1000, 15.0)
        t.integrate(z, rig.K, T, weight)
        hm = t.vbg.hashmap()
        buf = hm.active_buf_indices().numpy()
        buf = buf[np.lexsort(hm.key_tensor().numpy()[buf].T)]
        grids.append((t.vbg.attribute("tsdf").numpy().reshape(-1, 512)[buf],
                      t.vbg.attribute("weight").numpy().reshape(-1, 512)[buf]))
    (t_o3d, w_o3d), (t_own, w_own) = grids
    both = (w_o3d > 0) & (w_own > 0)
    assert both.sum() > 0.99 * (w_o3d > 0).sum() > 1000
    # identical but where float rounding puts a projection on the other side of a pixel edge
    # (this axis-aligned scene puts many voxels exactly on pixel edges)
    assert np.mean(np.abs(t_o3d - t_own)[both] < 1e-4) > 0.99


def _fuse_ring(t, rig, sc, n: int, weighted: bool = True) -> None:
    """Integrate ``n`` ring views of the raycaster ``sc`` (48 px, the rig's first face)."""
    from tests.synthetic_scan import render_depth
    for pos in ring_positions(n=n):
        T = np.eye(4)
        T[:3, :3] = rig.rotations[0]
        T[:3, 3] = pos
        z = render_depth(sc, rig.K, T, 48, 48).astype(np.float32)
        z[~np.isfinite(z)] = 0
        w = observation_weights(z, rig.K, sigma_per_z2=K_SIGMA, noise_floor_m=0.05,
                                min_incidence=0.1) if weighted else None
        t.integrate(z, rig.K, T, w)


def test_threaded_kernel_is_deterministic():
    """The compiled kernel on several threads gives bit-identical TSDF to one thread."""
    mesh = box_mesh()
    rig = Rig(res=48, sigma_per_z2=K_SIGMA, seed=1)
    sc = raycaster(mesh)
    grids = []
    for threads in (1, 2):
        t = WeightedTSDF(0.1, 4.0, 8, 1000, 15.0, threads=threads)
        _fuse_ring(t, rig, sc, 3)
        hm = t.vbg.hashmap()
        order = np.lexsort(hm.key_tensor().numpy()[hm.active_buf_indices().numpy()].T)
        buf = hm.active_buf_indices().numpy()[order]
        grids.append((t.vbg.attribute("tsdf").numpy()[buf], t.vbg.attribute("weight").numpy()[buf]))
    assert np.array_equal(grids[0][0], grids[1][0]) and np.array_equal(grids[0][1], grids[1][1])
    assert grids[0][1].max() > 0


def test_carving_stops_at_the_first_blocker_on_any_thread_count():
    """Rays along x through a unit grid with an occupied wall at x = 6: free exactly the voxels
    of the samples in [t0, t1] short of the wall, nothing else; the same grid on 1 and 2
    threads, and with one origin per ray."""
    import numba as nb

    from skyplan.geometry.occupancy import OccupancyGrid

    ys = np.arange(10.0)
    t0 = np.where(ys < 5, 0.0, 2.0)  # rays y >= 5 start 2 m out
    t1 = np.where(ys % 2 == 0, 9.0, 3.0)  # odd rays end before the wall
    dirs = np.tile([1.0, 0.0, 0.0], (10, 1))
    origins = np.stack([np.zeros(10), ys, np.zeros(10)], axis=1)
    grids = []
    for threads, per_ray in ((1, True), (2, True), (2, False)):
        nb.set_num_threads(threads)
        g = OccupancyGrid(np.zeros(3), np.full(3, 9.0), 1.0, 1)  # index i: centre at i - 1
        g.mark_occupied(np.array([[6.0, y, z] for y in range(10) for z in range(10)]))
        g.prepare()
        if per_ray:
            g.carve(origins, dirs, t0, t1, 0.25, no_return=False)
        else:
            for i in range(10):
                g.carve(origins[i], dirs[i:i + 1], t0[i:i + 1], t1[i:i + 1], 0.25, False)
        grids.append(g.free.copy())
    nb.set_num_threads(nb.config.NUMBA_NUM_THREADS)
    want = np.zeros_like(grids[0])
    ts = np.arange(40) * 0.25
    for i, y in enumerate(ys):
        t = ts[(ts >= t0[i]) & (ts <= t1[i]) & (ts < 5.5)]  # the wall's voxel: [5.5, 6.5)
        want[np.floor(t + 0.5).astype(int) + 1, int(y) + 1, 1] = True
    assert want.sum() == 3 * 6 + 2 * 4 + 2 * 4 + 3 * 2  # centres 0-5, 0-3, 2-5, 2-3
    for g in grids:
        assert np.array_equal(g, want)


def test_grid_growth_keeps_every_block():
    """A grid that starts at 8 blocks and grows (its own copy, not Open3D's slow rehash) ends
    with the same blocks and values as one that never grows, weighted and unit weights."""
    mesh = box_mesh()
    rig = Rig(res=48, sigma_per_z2=K_SIGMA, seed=2)
    sc = raycaster(mesh)
    for weighted in (True, False):
        grids = []
        for capacity in (8, 5000):
            t = WeightedTSDF(0.1, 4.0, 8, capacity, 15.0)
            _fuse_ring(t, rig, sc, 4, weighted)
            hm = t.vbg.hashmap()
            buf = hm.active_buf_indices().numpy()
            keys = hm.key_tensor().numpy()[buf]
            order = np.lexsort(keys.T)
            grids.append((keys[order], t.vbg.attribute("tsdf").numpy()[buf[order]],
                          t.vbg.attribute("weight").numpy()[buf[order]], hm.capacity()))
        (k0, t0, w0, c0), (k1, t1, w1, _) = grids
        assert c0 > 8 and len(k0) > 8  # it grew
        assert np.array_equal(k0, k1) and np.array_equal(t0, t1) and np.array_equal(w0, w1)
        assert w0.max() > 0


def test_save_writes_what_open3d_writes(tmp_path):
    """WeightedTSDF.save: the arrays of VoxelBlockGrid.save, in its order, and it loads."""
    mesh = box_mesh()
    rig = Rig(res=48, sigma_per_z2=K_SIGMA, seed=4)
    from tests.synthetic_scan import render_depth
    t = WeightedTSDF(0.1, 4.0, 8, 1000, 15.0)
    for pos in ring_positions(n=3):
        T = np.eye(4)
        T[:3, :3] = rig.rotations[0]
        T[:3, 3] = pos
        z = render_depth(raycaster(mesh), rig.K, T, 48, 48).astype(np.float32)
        z[~np.isfinite(z)] = 0
        t.integrate(z, rig.K, T, np.full_like(z, 0.5))
    t.vbg.save(str(tmp_path / "o3d.npz"))
    t.save(tmp_path / "own.npz")
    a, b = np.load(tmp_path / "o3d.npz"), np.load(tmp_path / "own.npz")
    assert a.files == b.files and len(a["key"]) == t.n_blocks > 0
    for k in a.files:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    back = o3d.t.geometry.VoxelBlockGrid.load(str(tmp_path / "own.npz"))
    assert back.hashmap().size() == t.n_blocks


def test_mesh_marking_is_the_triangle_samples():
    """OccupancyGrid.mark_mesh marks exactly the voxels that marking every point of
    triangle_sample_chunks (vertices, then each triangle's barycentric grid) marks."""
    from skyplan.geometry.occupancy import OccupancyGrid, triangle_sample_chunks

    rng = np.random.default_rng(7)
    V = rng.random((400, 3)) * [12.0, 9.0, 5.0]
    T = rng.integers(0, len(V), (900, 3))
    small = rng.integers(0, len(V), 300)  # and many small triangles, as a fused mesh has
    V = np.concatenate([V, V[small] + rng.normal(scale=0.2, size=(300, 3))])
    T = np.concatenate([T, np.stack([small, 400 + np.arange(300), np.roll(small, 1)], 1)])
    grids = [OccupancyGrid(V.min(0), V.max(0), 0.25, 2) for _ in range(2)]
    for chunk in triangle_sample_chunks(V, T, 0.125):
        grids[0].mark_occupied(chunk, margin=0.05)
    grids[1].mark_mesh(V, T, 0.125, margin=0.05)
    assert grids[0].occupied.sum() > 1000
    assert np.array_equal(grids[0].occupied, grids[1].occupied)
