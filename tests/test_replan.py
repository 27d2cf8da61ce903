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
                    ws.plan_map.read_bytes(), ws.plan_roadmap.read_bytes(),
                    *(a.tobytes() for a in ws.load_plan_graph())))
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


def _conflicts(pts: np.ndarray, nrm: np.ndarray, rr: float) -> int:
    """Pairs closer than ``rr`` facing the same side (the even sampling's conflict rule)."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(pts).query_pairs(rr * (1 - 1e-9), output_type="ndarray")
    return int(((nrm[pairs[:, 0]] * nrm[pairs[:, 1]]).sum(1) > -0.5).sum())


def test_even_extend_of_nothing_is_even_subsample_and_keeps_the_fixed_picks():
    from skyplan.geometry.sampling import disk_radius_for_spacing, even_extend, even_subsample

    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(0, 30, (6000, 2)), np.zeros(6000)]
    nrm = np.tile([0.0, 0.0, 1.0], (6000, 1))
    assert np.array_equal(even_extend(np.zeros((0, 3)), np.zeros((0, 3)), pts, nrm, 1.5, 2),
                          even_subsample(pts, 1.5, 2, nrm))
    left = pts[:, 0] < 15
    fx = pts[left][even_subsample(pts[left], 1.5, 7, nrm[left])]
    add = pts[~left][even_extend(fx, nrm[:len(fx)], pts[~left], nrm[~left], 1.5, 2)]
    allp, rr = np.concatenate([fx, add]), disk_radius_for_spacing(1.5)
    assert _conflicts(allp, np.tile([0.0, 0.0, 1.0], (len(allp), 1)), rr) == 0
    from scipy.spatial import cKDTree
    assert cKDTree(allp).query(pts)[0].max() < rr          # maximal: no gap anywhere


def test_replan_keeps_the_graph_points_where_the_map_is_settled(scene):
    """The replan's view-graph points: the earlier ones outside the change's band and the
    voxels whose neighbourhood changed state (recomputed here with whole-grid dilations),
    then an even extension over the new cloud there; the surface each view sees on them
    matches a fresh draw of the whole cloud."""
    from scipy import ndimage
    from scipy.spatial import cKDTree

    from skyplan.formats.viewgraph import read_graph_points
    from skyplan.formats.voxels import read_voxel_map
    from skyplan.geometry.change import changed_mask
    from skyplan.geometry.sampling import disk_radius_for_spacing

    ws, cfg, snap = scene["ws"], scene["cfg"], Workspace(scene["snap"])
    old_p, old_n = read_graph_points(snap.plan_graph)
    new_p, new_n = read_graph_points(ws.plan_graph)
    old_vm, vm = read_voxel_map(snap.plan_map), ws.load_voxel_map()
    tol = cfg.viewpoints.change_tolerance_voxels
    k = np.ones((3, 3, 3), bool)
    un = ndimage.binary_dilation(changed_mask(old_vm, vm, tol), k, iterations=tol + 1) | \
        ndimage.binary_dilation(old_vm.state != vm.state, k)
    assert un.any() and un.mean() < 0.2

    def inside(p):
        ijk, ok = vm.to_index(p)
        return ok & un[tuple(np.clip(ijk, 0, np.array(un.shape) - 1).T)]

    kept = old_p[~inside(old_p)]
    assert 0 < len(kept) < len(old_p)
    assert np.array_equal(new_p[:len(kept)], kept)               # byte for byte, in order
    assert np.array_equal(new_n[:len(kept)], old_n[~inside(old_p)])
    dense, dense_n = vp.read_surface(ws)
    fresh = new_p[len(kept):]
    d, j = cKDTree(dense).query(fresh)
    assert d.max() == 0 and inside(fresh).all()                  # new cloud points, inside
    geo = vp.standoff(vp.planning_config(cfg))
    rr = disk_radius_for_spacing(geo["spacing_m"] / cfg.viewpoints.graph_density)
    assert _conflicts(new_p, new_n, rr) == 0
    gap = cKDTree(new_p).query(dense[inside(dense)])[0]
    assert gap.max() < rr                                        # no gap where drawn anew
    # the surface each final view sees on them, against a fresh draw over the whole cloud
    mesh = vp.read_mesh(ws.voxel_mesh)
    fq, fqn, _ = vp.graph_points(dense, dense_n, mesh, cfg, geo)
    assert abs(len(new_p) / len(fq) - 1) < 0.03
    vs = ws.load_viewpoints()
    cams = vs.positions
    axes = vp.direction_from_angles(np.array([v.yaw_deg for v in vs.viewpoints]),
                                    np.array([v.pitch_deg for v in vs.viewpoints]))
    seen = []
    for q, qn in ((new_p, new_n), (fq, fqn)):
        ctx = vp.GraphContext(q, qn, vp.graph_area(mesh, len(q), geo), vm,
                              vp.raycasting_scene(*mesh), 0.5 * cfg.planning.voxel_size_m,
                              None, geo, cfg.planning.incidence_max_deg)
        seen.append(np.bincount(vp.graph_observations(cams, axes, ctx, cfg)[0],
                                minlength=len(cams)) * ctx.sample_area)
    rel = np.abs(seen[0] - seen[1]) / np.maximum(seen[1], 1e-9)
    assert abs(seen[0].sum() / seen[1].sum() - 1) < 0.02
    assert np.median(rel) < 0.05, np.median(rel)
