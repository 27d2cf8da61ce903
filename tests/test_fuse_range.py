"""`fuse.surface_range_m`: only depths within the range make surface, and the farther hits
never free a solid."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import yaml
from scipy.spatial import cKDTree

from skyplan.formats.voxels import FREE, read_voxel_map
from skyplan.steps import fuse, init
from skyplan.workspace import Workspace
from tests.synthetic_scan import Rig, box_mesh, inside_solids, ring_positions, write_scan


def fused(root, surface_range):
    settings = {"planning": {"voxel_size_m": 0.2, "occupancy_voxel_m": 0.4},
                "fuse": {"no_return_carve_m": 8.0, "surface_range_m": surface_range}}
    cfg_file = root.parent / f"{root.name}.yaml"
    cfg_file.write_text(yaml.safe_dump(settings))
    init.run(root, cfg_file)
    ws = Workspace(root)
    scan = write_scan(ws.scan_dir, box_mesh(), ring_positions(), Rig(res=32, seed=1))
    fuse.run(ws, progress=False)
    pts = np.asarray(o3d.io.read_point_cloud(str(ws.surface)).points)
    return ws, scan, pts


def test_surface_range_limits_the_surface_not_the_safety(tmp_path):
    rig_pos = ring_positions()
    far_ws, scan, _ = fused(tmp_path / "far", None)
    near_ws, _, near_pts = fused(tmp_path / "near", 5.0)
    # z-depth range: within 5 m + truncation along the face axis, so (5 + t) sqrt(3) at most
    d_near, _ = cKDTree(rig_pos).query(near_pts)
    assert d_near.max() <= (5.0 + 4 * 0.2) * np.sqrt(3.0)
    cfg = near_ws.load_config()
    near = fuse.integrate_frames(cfg, scan, keep_carving=False, progress=False)[0]
    cfg.fuse.surface_range_m = None
    far = fuse.integrate_frames(cfg, scan, keep_carving=False, progress=False)[0]
    assert near.n_observed_voxels() < 0.8 * far.n_observed_voxels()  # the far depths left out
    for ws in (far_ws, near_ws):
        vm = read_voxel_map(ws.occupancy)
        q = np.random.default_rng(0).uniform(*vm.bounds, size=(200_000, 3))
        q = q[inside_solids(q, margin=0.3)]
        assert len(q) > 1000 and not np.any(vm.state_at(q) == FREE)
