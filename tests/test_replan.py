"""Incremental replanning: a new structure beside the pavilion (known geometry) is replanned,
views far from it are kept byte for byte, an unchanged map replans nothing, and the update
is deterministic."""

from __future__ import annotations

import math
import shutil

import numpy as np
import open3d as o3d
import pytest

import tests.voxel_fixtures as vf
from skyplan.formats.viewpoints import viewpoints_to_dict
from skyplan.geometry.angles import camera_rotation
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.steps import viewpoints as vp
from skyplan.workspace import Workspace
from tests.test_viewpoints import PAVILION, coarse_cfg

SHED_LO, SHED_HI = np.array([9.0, -2.0, 0.0]), np.array([12.0, 2.0, 3.0])  # the new structure


def _entries(ws: Workspace) -> dict[int, dict]:
    return {e["id"]: e for e in viewpoints_to_dict(ws.load_viewpoints())["viewpoints"]}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replan")
    cfg = coarse_cfg()
    ws = Workspace(tmp / "ws")
    ws.root.mkdir()
    ws.save_config(cfg)
    vf.write_perfect_voxels(ws, PAVILION, ground_half=21.0, cfg=cfg)
    vp.run(ws, cfg)
    before = _entries(ws)
    same = vp.run(ws, cfg)                       # the same map again
    snap = tmp / "snap"
    shutil.copytree(ws.root, snap)
    vf.write_perfect_voxels(ws, [*PAVILION, vf.box(SHED_LO, SHED_HI)], ground_half=21.0,
                            cfg=cfg)
    shutil.copytree(ws.voxels_dir, tmp / "voxels_new")
    shutil.copy(ws.manifest_path("fuse"), tmp / "fuse_new.json")
    res = vp.run(ws, cfg)
    return {"ws": ws, "cfg": cfg, "before": before, "same": same, "res": res, "tmp": tmp,
            "snap": snap}


def _shed_points(n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """Area samples of the shed's exposed faces (walls and roof) with outward normals."""
    v, t = vf.box(SHED_LO, SHED_HI)
    p, _, nrm, _ = sample_mesh_area(v, t, n, 3)
    keep = p[:, 2] > 1e-6                        # the bottom lies on the ground
    return p[keep], nrm[keep]


def _sees(vs, pts, nrm, cfg, mesh) -> np.ndarray:
    """(views, points) bool: in frame, within the GSD range, below the incidence limit and
    unoccluded in ``mesh`` (computed here from the camera model, not by the planner)."""
    cam, d_max = cfg.camera, vp.standoff(cfg)["range_limit_m"]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh[0].astype(np.float32)),
                        o3d.core.Tensor(mesh[1].astype(np.uint32)))
    out = np.zeros((len(vs.viewpoints), len(pts)), bool)
    cos_max = math.cos(math.radians(cfg.planning.incidence_max_deg))
    for i, v in enumerate(vs.viewpoints):
        R = camera_rotation(v.yaw_deg, v.pitch_deg)
        d = pts - np.asarray(v.position)
        rng = np.linalg.norm(d, axis=1)
        c = d @ R                                 # camera frame: x right, y down, z forward
        z = np.maximum(c[:, 2], 1e-9)
        u = cam.fx_px * c[:, 0] / z + 0.5 * cam.width_px
        w = cam.fy_px * c[:, 1] / z + 0.5 * cam.height_px
        ok = ((c[:, 2] > 0) & (u >= 0) & (u < cam.width_px) & (w >= 0) & (w < cam.height_px)
              & (rng <= d_max) & (-(d / rng[:, None] * nrm).sum(1) >= cos_max))
        j = np.flatnonzero(ok)
        if len(j):
            rays = np.concatenate([np.repeat([v.position], len(j), 0), d[j] / rng[j, None]], 1)
            hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
            out[i, j[hit >= rng[j] - 0.05]] = True
    return out


def test_unchanged_map_replans_nothing(scene):
    d = scene["same"].stats["replan"]
    assert d["mode"] == "incremental"
    assert (d["added"], d["removed"], d["changed_voxels"]) == (0, 0, 0)
    assert _entries(Workspace(scene["snap"])) == scene["before"]


def test_far_views_are_kept_byte_identically(scene):
    ws, before, cfg = scene["ws"], scene["before"], scene["cfg"]
    after = _entries(ws)
    reach = vp.standoff(cfg)["range_limit_m"]
    # distance of each earlier camera to the shed's box
    far = [i for i, e in before.items()
           if np.linalg.norm(np.maximum(0, np.maximum(SHED_LO - e["position"],
                                                      np.asarray(e["position"]) - SHED_HI)))
           > reach]
    assert len(far) > 0.5 * len(before)
    assert all(after.get(i) == before[i] for i in far), "a far view changed"
    d = scene["res"].stats["replan"]
    assert d["mode"] == "incremental" and d["added"] > 0 and d["removed"] > 0
    assert d["kept"] + d["removed"] == len(before)
    assert set(after) == (set(before) - set(d["removed_ids"])) | set(d["added_ids"])
    assert min(d["added_ids"]) > max(before)


def test_views_that_saw_the_shed_are_replanned(scene):
    cfg = scene["cfg"]
    pts, nrm = _shed_points()
    mesh = vf.merge(*PAVILION, vf.box(SHED_LO, SHED_HI), vf.ground(21.0))
    earlier = Workspace(scene["snap"]).load_viewpoints()
    saw = _sees(earlier, pts, nrm, cfg, mesh).any(axis=1)
    assert saw.sum() >= 3
    removed = set(scene["res"].stats["replan"]["removed_ids"])
    assert {v.id for v, s in zip(earlier.viewpoints, saw, strict=True) if s} <= removed


def test_coverage_of_the_shed_is_restored_as_well_as_a_full_plan(scene, tmp_path):
    ws, cfg = scene["ws"], scene["cfg"]
    pts, nrm = _shed_points()
    mesh = vf.merge(*PAVILION, vf.box(SHED_LO, SHED_HI), vf.ground(21.0))
    k = cfg.planning.min_views
    inc = (_sees(ws.load_viewpoints(), pts, nrm, cfg, mesh).sum(0) >= k).mean()
    earlier = (_sees(Workspace(scene["snap"]).load_viewpoints(), pts, nrm, cfg, mesh).sum(0)
               >= k).mean()
    full_ws = Workspace(tmp_path / "full")
    shutil.copytree(ws.root, full_ws.root)
    res = vp.run(full_ws, cfg, full=True)
    assert res.stats["replan"]["mode"] == "full"
    full = (_sees(full_ws.load_viewpoints(), pts, nrm, cfg, mesh).sum(0) >= k).mean()
    assert earlier < 0.5 < full
    assert inc >= full - 0.05, (inc, full)


def test_replan_is_deterministic(scene, tmp_path):
    out = []
    for name in ("a", "b"):
        ws = Workspace(tmp_path / name)
        shutil.copytree(scene["snap"], ws.root)
        shutil.rmtree(ws.voxels_dir)
        shutil.copytree(scene["tmp"] / "voxels_new", ws.voxels_dir)
        shutil.copy(scene["tmp"] / "fuse_new.json", ws.manifest_path("fuse"))
        vp.run(ws, scene["cfg"])
        out.append((ws.viewpoints.read_bytes(), ws.viewpoints_csv.read_bytes(),
                    ws.plan_map.read_bytes(), ws.plan_roadmap.read_bytes()))
    assert out[0] == out[1]
    assert out[0][0] == scene["ws"].viewpoints.read_bytes()


def test_settings_change_or_switch_off_plans_in_full(scene, tmp_path):
    ws = Workspace(tmp_path / "w")
    shutil.copytree(scene["snap"], ws.root)
    assert vp.previous_plan(ws, scene["cfg"])[0] is not None
    assert vp.previous_plan(ws, scene["cfg"], full=True) == (None, "--full")
    off = coarse_cfg(viewpoints={"incremental": False})
    assert vp.previous_plan(ws, off)[0] is None
    other = coarse_cfg(planning={"gsd_m": 0.0009})
    assert "settings" in vp.previous_plan(ws, other)[1]
    ws.viewpoints.write_text(ws.viewpoints.read_text().replace('"yaw_deg": ', '"yaw_deg": 1', 1))
    assert "differ" in vp.previous_plan(ws, scene["cfg"])[1]
