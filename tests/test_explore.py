"""`skyplan explore`: the fleet explores an unknown box building seeing it only through the
rendered sensor; every flown segment keeps the safety distance from the ground truth."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest

from skyplan.config import FleetConfig, FleetDrone, SkyplanConfig
from skyplan.formats.exploration import read_exploration
from skyplan.formats.scan import NO_RETURN, ScanSet, read_scan
from skyplan.formats.voxels import OCCUPIED
from skyplan.geometry import frontier
from skyplan.geometry.flight import resolve_fleet
from skyplan.geometry.raycast import DepthRenderer
from skyplan.pipeline import STEPS
from skyplan.steps import explore as step
from skyplan.steps import fuse
from skyplan.workspace import Workspace, file_digest
from tests.box_scene import box_building, write_box_scene
from tests.util import run_cli

pytestmark = pytest.mark.slow


def small_cfg() -> SkyplanConfig:
    cfg = SkyplanConfig()
    cfg.scanner.face_resolution_px = 24
    cfg.planning.voxel_size_m = 0.25
    cfg.planning.occupancy_voxel_m = 0.5
    cfg.fuse.no_return_carve_m = 8.0
    cfg.explore.margin_m = 4.0
    cfg.explore.ceiling_margin_m = 4.0
    cfg.fleet = FleetConfig(drones=[FleetDrone(id="A", airport=(-8.0, -7.0, 0.0)),
                                    FleetDrone(id="B", airport=(8.0, -7.0, 0.0))])
    return cfg


def dense(p: np.ndarray, step: float = 0.05) -> np.ndarray:
    seg = np.diff(p, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(int))
    return np.concatenate([p[i] + seg[i] * np.linspace(0, 1, k, endpoint=False)[:, None]
                           for i, k in enumerate(n)] + [p[-1:]])


@pytest.fixture(scope="module")
def direct(tmp_path_factory):
    """The planner alone, given only a sense callback: the mesh object is out of its reach
    (every ground-truth geometry query and scene loader raises while it runs)."""
    v, t, _ = box_building()
    renderer = DepthRenderer(v, t)
    folder = tmp_path_factory.mktemp("frames")
    (folder / "depth").mkdir()
    cfg = small_cfg()
    rig = step.SimulatedRig(renderer, cfg, folder)
    object_bounds = (np.array([-5.2, -4.2, 0.0]), np.array([5.2, 4.2, 3.4]))

    def forbidden(*a, **k):
        raise AssertionError("the planner queried the ground truth")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(DepthRenderer, "distance", forbidden)
        mp.setattr(DepthRenderer, "closest", forbidden)
        mp.setattr("skyplan.scenes.load_scene", forbidden)
        mp.setattr("skyplan.scenes.get_scene", forbidden)
        res = frontier.explore(rig.sense, resolve_fleet(cfg),
                               step.block_of(cfg, object_bounds), cfg)
    return cfg, res, rig, renderer


def test_exploration_is_safe_against_ground_truth(direct):
    cfg, res, _, renderer = direct
    safety = cfg.drone.safety_distance_m
    for r in res.drones:
        p = np.asarray(r.path)
        assert np.allclose(p[0], r.spec.airport) and np.allclose(p[-1], r.spec.airport)
        # take-off and landing columns are vertical above the airport
        assert np.allclose(p[1, :2], p[0, :2], atol=0.01)
        assert np.allclose(p[-2, :2], p[-1, :2], atol=0.01)
        d = renderer.distance(dense(p[1:-1]))
        assert d.min() >= safety, (r.spec.id, d.min())  # 0 violations
        assert p[1:-1, 2].min() >= cfg.drone.min_altitude_m - 1e-6


def test_exploration_observes_the_building(direct):
    cfg, res, rig, renderer = direct
    assert all(r.stop == "no reachable frontier" for r in res.drones)
    assert all(r.tasks > 0 for r in res.drones)  # the transport shared the tasks out
    # ground-truth surface of walls, roof and eave undersides: all seen by the fleet's frames
    v, t, lab = box_building()
    keep = lab != 0
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                     o3d.utility.Vector3iVector(t[keep]))
    o3d.utility.random.seed(0)
    gt = np.asarray(mesh.sample_points_uniformly(4000).points)
    # rebuild the map from the written frames alone and check the occupied voxels
    emap = frontier.ExplorationMap(*res.region, *res.block, cfg)
    for i in range(len(rig.positions)):
        fr = rig.frames[6 * i:6 * i + 6]
        sc = ScanSet(root=rig.folder, frames=fr, no_return_value=NO_RETURN)
        dn = [sc.load_depth_and_no_return(f) for f in fr]
        emap.integrate(frontier.Frames(depth=np.stack([d for d, _ in dn]),
                                       no_return=np.stack([n for _, n in dn]), K=fr[0].K,
                                       world_T_cam=np.stack([f.world_T_cam for f in fr])))
    vm = emap.voxel_map()
    idx, inside = vm.to_index(gt)
    assert inside.all()
    near = np.zeros(len(gt), bool)
    for off in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
        q = np.clip(idx + off, 0, np.asarray(vm.shape) - 1)
        near |= vm.state[q[:, 0], q[:, 1], q[:, 2]] == OCCUPIED
    assert near.mean() >= 0.95, near.mean()
    # no occupied voxel is far from the true surface (the map is built from sensing only)
    occ = vm.centers(np.argwhere(vm.state == OCCUPIED))
    assert np.quantile(renderer.distance(occ), 0.99) <= 0.87 * vm.voxel_size  # half diagonal
    # coverage over time only grows; the block ends known
    obs = [e["observed_surface_m2"] for e in res.timeline]
    assert obs[-1] > obs[0] and res.final["unknown_fraction"] < 0.2


def test_explore_step_cli_scan_artifacts_and_rerun(direct, tmp_path):
    cfg, res, rig, _ = direct
    ws = Workspace(tmp_path / "ws")
    ws.root.mkdir()
    ws.save_config(cfg)
    write_box_scene(ws.root)
    r = run_cli("explore", ws.root, check=True)
    assert "legs" in r.stderr and "batteries" in r.stderr
    rec = read_exploration(ws.exploration)
    # the step flies exactly what the planner alone flew
    assert [d["id"] for d in rec["drones"]] == [r.spec.id for r in res.drones]
    for d, run in zip(rec["drones"], res.drones, strict=True):
        assert np.allclose(d["path"], np.asarray(run.path), atol=1e-3)
        seg = np.linalg.norm(np.diff(d["path"], axis=0), axis=1).sum()
        assert d["length_m"] == pytest.approx(seg, abs=0.01)
        assert d["duration_s"] > cfg.drone.takeoff_landing_s + seg / cfg.drone.speed_mps - 1
        assert 0 < d["batteries"] < 1
    assert rec["length_m"] == pytest.approx(sum(d["length_m"] for d in rec["drones"]))
    tl = rec["timeline"]
    assert [e["elapsed_s"] for e in tl] == sorted(e["elapsed_s"] for e in tl)
    assert ws.exploration_plot.stat().st_size > 1000
    sc = read_scan(ws.scan_dir)
    assert len(sc.frames) == 6 * rec["senses"] == 6 * len(rig.positions)
    # `run` sees explore as the scan stage's provider and keeps it; fuse reads it unchanged
    assert STEPS[0].provider(ws)[0].name == "explore"
    out = fuse.run(ws, cfg, progress=False)
    assert out.surface_points > 1000
    before = file_digest(ws.scan_dir)
    r = run_cli("run", ws.root, "--to", "fuse", check=True)
    assert file_digest(ws.scan_dir) == before
    assert json.loads(ws.manifest_path("explore").read_text())["legs"] == res.legs


def test_explore_without_scene_fails_cleanly(tmp_path):
    ws = Workspace(tmp_path / "ws")
    ws.root.mkdir()
    ws.save_config(small_cfg())
    r = run_cli("explore", ws.root)
    assert r.returncode != 0 and "gt_mesh.ply" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not ws.scan_dir.exists()
