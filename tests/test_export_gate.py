"""The export gate: changing anything a validation depended on makes export-missions refuse."""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import pytest
import yaml

from skyplan.errors import SafetyError
from skyplan.formats.voxels import (
    OCCUPIED,
    VoxelMap,
    esdf_from_state,
    read_voxel_map,
    write_voxel_map,
)
from skyplan.steps import assign, export_missions, route, validate
from skyplan.workspace import Workspace
from tests.routing_scenes import box_map, config, viewpoint_set
from tests.test_route import _workspace
from tests.util import run_cli

FLEET = [{"id": "A", "airport": (-12.0, -12.0, 0.0)}]


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A planned, validated workspace around one box, with a ground-truth scene mesh."""
    tmp_path = tmp_path_factory.mktemp("gate")
    vm = box_map(boxes=[((-2.0, -2.0, 0.0), (2.0, 2.0, 6.0))])
    cfg = config(fleet=FLEET)
    ring = [[6 * np.cos(a), 6 * np.sin(a), 4.0] for a in np.linspace(0, 2 * np.pi, 8,
                                                                      endpoint=False)]
    ws = _workspace(tmp_path, vm, viewpoint_set(ring), cfg)
    box = o3d.geometry.TriangleMesh.create_box(4.0, 4.0, 6.0).translate((-2.0, -2.0, 0.0))
    ws.scene_dir.mkdir()
    o3d.io.write_triangle_mesh(str(ws.gt_mesh), box)
    assign.run(ws, cfg)
    route.run(ws, cfg)
    assert validate.run(ws, cfg).ok
    return ws


def _copy(planned, tmp_path) -> Workspace:
    shutil.copytree(planned.root, tmp_path / "ws")
    return Workspace(tmp_path / "ws")


def _refusal(ws) -> str:
    proc = run_cli("export-missions", ws.root, "--format", "qgc-plan")
    assert proc.returncode == SafetyError.exit_code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert not ws.missions_dir.exists()
    return lines[0]


def test_gate_passes_then_refuses_each_change(planned, tmp_path):
    ws = _copy(planned, tmp_path)
    # an untouched workspace exports
    cfg = ws.load_config()
    export_missions.run(ws, cfg, ["qgc-plan"], out=tmp_path / "ok")
    assert (tmp_path / "ok" / "index.json").exists()

    # 1. safety distance raised after validate (the plan may now be too close)
    data = yaml.safe_load(ws.config_path.read_text())
    data["drone"]["safety_distance_m"] = 6.0
    ws.config_path.write_text(yaml.safe_dump(data))
    line = _refusal(ws)
    assert "drone.safety_distance_m" in line and "1.0 -> 6.0" in line
    with pytest.raises(SafetyError, match="violation"):  # and it really is unsafe now
        validate.run(ws, ws.load_config())
    assert json.loads(ws.validation.read_text())["ok"] is False
    data["drone"]["safety_distance_m"] = 1.0
    ws.config_path.write_text(yaml.safe_dump(data))
    assert validate.run(ws, ws.load_config()).ok


@pytest.mark.parametrize("change", ["voxels", "scene", "scene_removed", "assignment", "fuse_cfg"])
def test_gate_refuses(planned, tmp_path, change):
    ws = _copy(planned, tmp_path)
    if change == "voxels":  # occupied voxels added next to the box
        vm = read_voxel_map(ws.occupancy)
        st = vm.state.copy()
        idx, _ = vm.to_index(np.array([[3.0, 0.0, 3.0]]))
        st[idx[0, 0]:idx[0, 0] + 4, :, :idx[0, 2] + 2] = OCCUPIED
        write_voxel_map(ws.occupancy, VoxelMap(st, esdf_from_state(st, vm.voxel_size),
                                               vm.origin, vm.voxel_size))
        key = "voxels/occupancy.npz changed"
    elif change == "scene":  # a taller building in the ground truth
        box = o3d.geometry.TriangleMesh.create_box(4.0, 4.0, 9.0).translate((-2.0, -2.0, 0.0))
        o3d.io.write_triangle_mesh(str(ws.gt_mesh), box)
        key = "scene/gt_mesh.ply changed"
    elif change == "scene_removed":
        ws.gt_mesh.unlink()
        key = "scene/gt_mesh.ply was removed"
    elif change == "assignment":
        ws.assignment.write_text(ws.assignment.read_text().replace('"method"', '"method" ', 1))
        key = "assignment.json changed"
    else:
        data = yaml.safe_load(ws.config_path.read_text())
        data["planning"]["occupancy_voxel_m"] = 1.0
        ws.config_path.write_text(yaml.safe_dump(data))
        key = "planning.occupancy_voxel_m"
    assert key in _refusal(ws)


def test_old_validation_without_basis_is_refused(planned, tmp_path):
    ws = _copy(planned, tmp_path)
    import json

    rep = json.loads(ws.validation.read_text())
    del rep["basis"]
    ws.validation.write_text(json.dumps(rep))
    assert "incomplete validation" in _refusal(ws)
