"""`scan` + `fuse` on every built-in scene, and imported TUM / Open3D sequences vs direct scans."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import open3d.core as o3c
import pytest
import yaml

from skyplan.formats.scan import read_scan
from skyplan.formats.voxels import FREE, UNKNOWN, read_voxel_map
from skyplan.steps import fuse, import_depth, init, scan
from skyplan.workspace import Workspace
from tests.synthetic_scan import (
    Rig,
    box_mesh,
    raycaster,
    ring_positions,
    visible_samples,
    write_open3d_sequence,
    write_scan,
    write_tum_sequence,
)
from tests.util import run_cli

SCENE_SETTINGS = {
    "planning": {"voxel_size_m": 0.25, "occupancy_voxel_m": 0.5},
    "scanner": {"face_resolution_px": 32},
    "scan": {"spacing_m": 5.0, "ring_step_m": 4.0, "outer_rings": 1},
    "fuse": {"no_return_carve_m": 8.0},
}


def _dist(mesh, pts):
    return raycaster(mesh).compute_distance(o3c.Tensor(np.asarray(pts, np.float32))).numpy()


def _inside(mesh, pts):
    return raycaster(mesh).compute_occupancy(o3c.Tensor(np.asarray(pts, np.float32))).numpy() > 0


def surface_errors(gt, fused_mesh, scan_set, vs, n=20000):
    """(symmetric chamfer, completeness within 1.5 voxels) of the surface the scan saw."""
    o3d.utility.random.seed(1)
    fpts = np.asarray(fused_mesh.sample_points_uniformly(n).points)
    gpts, seen = visible_samples(gt, scan_set, n, max_range=6.0)
    assert seen.mean() > 0.05
    d_fg = _dist(gt, fpts)
    d_gf = _dist(fused_mesh, gpts[seen])
    return 0.5 * (d_fg.mean() + d_gf.mean()), float(np.mean(d_gf <= 1.5 * vs))


def check_scene_fusion(tmp_path, scene, min_free=1.0):
    """init --scene + scan + fuse, then the issue's surface and occupancy checks."""
    cfg_file = tmp_path / "cfg.yaml"
    cfg_file.write_text(yaml.safe_dump(SCENE_SETTINGS))
    ws = Workspace(tmp_path / "ws")
    init.run(ws.root, cfg_file, scene=scene)
    scan.run(ws)
    res = fuse.run(ws, progress=False)
    cfg = ws.load_config()
    vs, ovs = cfg.planning.voxel_size_m, cfg.planning.occupancy_voxel_m
    gt = o3d.io.read_triangle_mesh(str(ws.gt_mesh))
    fm = o3d.io.read_triangle_mesh(str(ws.voxel_mesh))
    sc = read_scan(ws.scan_dir)
    chamfer, completeness = surface_errors(gt, fm, sc, vs)
    assert chamfer <= 1.5 * vs, chamfer
    assert completeness >= 0.95, completeness
    # normals point out of the solids
    pc = o3d.io.read_point_cloud(str(ws.surface))
    p, nrm = np.asarray(pc.points), np.asarray(pc.normals)
    near = _dist(gt, p) < 0.5 * vs
    assert np.mean(~_inside(gt, (p + 0.5 * vs * nrm)[near])) > 0.95
    # occupancy: solids never free, space around the flown path free
    vm = read_voxel_map(ws.occupancy)
    lo, hi = vm.bounds
    rng = np.random.default_rng(0)
    q = rng.uniform(lo, hi, size=(600_000, 3))
    # inside the solids by more than half a TSDF voxel: within that band the fused surface
    # may sit on either side of a planning voxel face (a thin eave can clip a voxel a ray
    # passed under while the fused underside has a hole there)
    q = q[_inside(gt, q) & (_dist(gt, q) > 0.5 * vs)]
    assert len(q) > 500 and not np.any(vm.state_at(q) == FREE)
    path = sc.rig_poses
    q = path[rng.integers(0, len(path), 10000)] + rng.uniform(-1, 1, size=(10000, 3))
    q = q[~_inside(gt, q) & (_dist(gt, q) >= 2 * ovs)]
    assert len(q) > 5000 and np.mean(vm.state_at(q) == FREE) >= min_free
    assert 0 < res.unknown_fraction < 1 and np.all(vm.state[0] == UNKNOWN)


@pytest.mark.parametrize("name", ["pavilion", pytest.param("complex", marks=pytest.mark.slow),
                                  "sculpture"])
def test_builtin_scene_scan_and_fuse(tmp_path, name):
    check_scene_fusion(tmp_path, name)


@pytest.mark.slow
def test_unseen_mesh_scene_scan_and_fuse(tmp_path):
    """An imported building (OBJ): an L-shaped block with a round tower, off-centre."""
    parts = [((0, 0, 0), (14, 5, 6)), ((0, 5, 0), (5, 12, 9))]
    mesh = o3d.geometry.TriangleMesh()
    for lo, hi in parts:
        b = o3d.geometry.TriangleMesh.create_box(*np.subtract(hi, lo))
        b.translate(lo)
        mesh += b
    tower = o3d.geometry.TriangleMesh.create_cylinder(2.0, 12.0, resolution=24)
    tower.translate((11.0, 9.0, 6.0))
    mesh += tower
    ground = o3d.geometry.TriangleMesh.create_box(50.0, 50.0, 0.5)
    ground.translate((-18.0, -18.0, -0.5))
    mesh += ground
    mesh.translate((100.0, -40.0, 3.0))  # the importer re-centres it
    path = tmp_path / "building.obj"
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    # its ground ends 1.5 m past the scan's outer ring: next to the slab's corners the fused
    # surface's edge (TSDF skirt) keeps a few voxels unknown, hence 99.9 % instead of all
    check_scene_fusion(tmp_path, path, min_free=0.999)


def test_imported_sequences_fuse_to_the_direct_scan_surface(tmp_path):
    """TUM and Open3D sequences of the same frames fuse to the same surface as the scan."""
    mesh = box_mesh()
    rig = Rig(res=48, seed=5, mark_no_return=False)
    settings = {"planning": {"voxel_size_m": 0.15, "occupancy_voxel_m": 0.5},
                "fuse": {"no_return_carve_m": 0.0}}
    cfg_file = tmp_path / "cfg.yaml"
    cfg_file.write_text(yaml.safe_dump(settings))
    direct = Workspace(tmp_path / "direct")
    init.run(direct.root, cfg_file)
    sc = write_scan(direct.scan_dir, mesh, ring_positions(n=6), rig)
    depths = [sc.load_depth(f) for f in sc.frames]
    poses = [f.world_T_cam for f in sc.frames]
    K = sc.frames[0].K
    intr = write_tum_sequence(tmp_path / "tum", depths, poses, K)
    write_open3d_sequence(tmp_path / "o3d", depths, poses, K)
    surfaces = {}
    for name, src, extra in (("tum", tmp_path / "tum", ["--intrinsics", intr]),
                             ("open3d", tmp_path / "o3d", [])):
        ws = Workspace(tmp_path / name)
        init.run(ws.root, cfg_file)
        if name == "tum":  # through the CLI once
            assert "tum" in run_cli("import-depth", ws.root, src, *extra, check=True).stderr
        else:
            assert import_depth.run(ws, src).layout == "open3d"
        fuse.run(ws, progress=False)
        surfaces[name] = o3d.io.read_triangle_mesh(str(ws.voxel_mesh))
    fuse.run(direct, progress=False)
    ref = o3d.io.read_triangle_mesh(str(direct.voxel_mesh))
    o3d.utility.random.seed(2)
    rp = np.asarray(ref.sample_points_uniformly(20000).points)
    for name, m in surfaces.items():
        mp = np.asarray(m.sample_points_uniformly(20000).points)
        both = 0.5 * (_dist(ref, mp).mean() + _dist(m, rp).mean())
        assert both < 0.1 * 0.15, (name, both)  # same surface, to a tenth of a voxel
        assert abs(m.get_surface_area() - ref.get_surface_area()) < 0.01 * ref.get_surface_area()
    # and that surface is the ground truth's
    chamfer, completeness = surface_errors(mesh, ref, sc, 0.15)
    assert chamfer <= 1.5 * 0.15 and completeness >= 0.95
