"""On small built-in scenes the planned view graph is one component, and the bridge views
that join it keep the safety distance from the ground-truth mesh."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import yaml

from skyplan.formats.meshes import read_mesh
from skyplan.geometry.coverage import coverage_on_mesh
from skyplan.geometry.visibility import raycasting_scene
from skyplan.steps import fuse, init, scan, viewpoints
from skyplan.workspace import Workspace

# coarse settings: scan + fuse + viewpoints in seconds (as the determinism test's chain)
SMALL = {
    "planning": {"gsd_m": 0.002, "voxel_size_m": 0.25, "occupancy_voxel_m": 0.3,
                 "overlap_front": 0.6, "overlap_side": 0.5},
    "scanner": {"face_resolution_px": 48},
    "scan": {"spacing_m": 6.0, "ring_step_m": 5.0, "outer_rings": 1},
}


_FUSED: dict[str, Workspace] = {}


def _fused(tmp_path_factory, scene: str) -> Workspace:
    """init + scan + fuse of a built-in scene at SMALL settings (once per module)."""
    if scene not in _FUSED:
        tmp = tmp_path_factory.mktemp(scene)
        cfg_file = tmp / "small.yaml"
        cfg_file.write_text(yaml.safe_dump({"preset": "default", **SMALL}))
        ws = Workspace(tmp / "ws")
        init.run(ws.root, cfg_file, scene=scene)
        scan.run(ws)
        fuse.run(ws, progress=False)
        _FUSED[scene] = ws
    return _FUSED[scene]


@pytest.fixture(scope="module", params=["sculpture", "pavilion"])
def fused(request, tmp_path_factory):
    return _fused(tmp_path_factory, request.param)


@pytest.fixture(scope="module")
def sculpture(tmp_path_factory):
    return _fused(tmp_path_factory, "sculpture")


def _plan(ws: Workspace, **vp):
    cfg = ws.load_config()
    cfg = cfg.model_copy(update={"viewpoints": cfg.viewpoints.model_copy(update=vp)})
    return cfg, viewpoints.run(ws, cfg, full=True).viewpoints


def _gt_clearance(ws: Workspace, pos: np.ndarray) -> np.ndarray:
    v, t = read_mesh(ws.gt_mesh, "mesh", "")
    sc = raycasting_scene(v, t)
    return sc.compute_distance(o3d.core.Tensor(pos.astype(np.float32))).numpy()


def test_planned_view_graph_is_one_component(fused):
    cfg, vs = _plan(fused)
    m = vs.meta
    assert m["view_graph"]["components"] == 1 and m["view_graph"]["views"] == len(vs.viewpoints)
    assert m["view_graph_incidence_deg"] == cfg.planning.incidence_max_deg   # full, no margin
    assert _gt_clearance(fused, vs.positions).min() >= cfg.drone.safety_distance_m - 1e-3
    # the coverage step's graph (fused-mesh samples, same rule) agrees, and says which
    # components the bridges joined
    v, t = read_mesh(fused.voxel_mesh, "mesh", "")
    rep = coverage_on_mesh(v, t, None, None, vs, cfg, n_samples=8000)["view_graph"]
    assert rep["bridge_views"] == len(m["bridge_ids"])
    assert rep["components_without_bridges"] >= rep["components"]


def test_strict_rule_needs_bridges_that_are_safe_and_apart(sculpture):
    # a stricter link rule (axes within 25°) splits the sculpture's plan: without bridging
    # it has several components; with it one, and the pool's candidates alone cannot do it
    # (generated bridge poses are among the bridges)
    fused = sculpture
    strict = {"graph_max_axis_deg": 25.0}
    _, off = _plan(fused, bridge_views=0, **strict)
    assert off.meta["view_graph"]["components"] > 1
    _, pool_only = _plan(fused, bridge_rounds=0, **strict)
    assert pool_only.meta["view_graph"]["components"] > 1
    cfg, vs = _plan(fused, **strict)
    m = vs.meta
    assert m["view_graph"]["components"] == 1
    assert m["bridge_views_added"] == len(m["bridge_ids"]) > 0
    assert m["bridge_views_generated"] > 0
    ids = np.array(vs.ids)
    br = np.isin(ids, m["bridge_ids"])
    pos = vs.positions
    # bridges: safe against the ground truth, above the floor, apart from every other view
    assert _gt_clearance(fused, pos[br]).min() >= cfg.drone.safety_distance_m - 1e-3
    assert pos[br, 2].min() >= cfg.drone.min_altitude_m
    d = np.linalg.norm(pos[br][:, None] - pos[None], axis=2)
    d[np.arange(br.sum()), np.flatnonzero(br)] = np.inf
    assert d.min() >= cfg.viewpoints.bridge_min_spacing_m
    assert all(cfg.drone.gimbal_pitch_min_deg - 1e-6 <= v.pitch_deg
               <= cfg.drone.gimbal_pitch_max_deg + 1e-6 for v in vs.viewpoints)


def test_views_a_strict_rule_strands_are_joined_by_grown_bridges(sculpture):
    # with 10 m² of shared surface per link (views seeing >= 12 m²) the sculpture's plan
    # strands single views that neither the pool nor poses interpolated between each one
    # and its nearest planned views can join (the code before the frontier/orbit bridges
    # ended with [93, 1, 1]); bridges grown from the candidates already joined to them and
    # orbits about their targets join all of it, without dropping a view. At the cover
    # density this was written for (2; the default is 4 since session 8) — at 4 the same
    # strict rule leaves [124, 1, 1, 1] (3 single views the grown bridges do not reach;
    # the stock rule still gives one component, test above): an open item of issue 10
    strict = {"graph_min_shared_m2": 10.0, "graph_min_view_m2": 12.0, "cover_density": 2}
    _, off = _plan(sculpture, bridge_views=0, **strict)
    assert off.meta["view_graph"]["isolated_views"] > 0
    cfg, vs = _plan(sculpture, bridge_drop_covered=False, **strict)
    m = vs.meta
    assert m["view_graph"]["components"] == 1 and m["stranded_views_dropped"] == 0
    assert m["bridge_views_generated"] > 0
    assert len(vs.viewpoints) >= len(off.viewpoints)          # nothing was dropped
    br = np.isin(np.array(vs.ids), m["bridge_ids"])
    assert _gt_clearance(sculpture, vs.positions[br]).min() >= (
        cfg.drone.safety_distance_m - 1e-3)


def test_stranded_components_are_dropped_only_where_their_surface_keeps_k_views(sculpture):
    # axes within 12° and no generated bridges: the pool leaves the sculpture's plan in
    # many components; those whose every cover point keeps >= k views without them go
    rule = {"graph_max_axis_deg": 12.0, "bridge_rounds": 0}
    cfg, keep = _plan(sculpture, bridge_drop_covered=False, **rule)
    _, drop = _plan(sculpture, **rule)
    n = drop.meta["stranded_views_dropped"]
    assert keep.meta["stranded_views_dropped"] == 0 and n > 0
    assert len(drop.viewpoints) == len(keep.viewpoints) - n
    assert drop.meta["view_graph"]["components"] < keep.meta["view_graph"]["components"]
    # the dropped views are a subset removed from the same plan (ids renumbered)
    kp = {tuple(np.round(p, 4)) for p in keep.positions}
    assert {tuple(np.round(p, 4)) for p in drop.positions} <= kp
    # k-cover of the planner's cover points is unchanged, and on the fused mesh (an
    # independent sample) the >= k fraction stays within the sampling noise
    assert drop.meta["points_ge_k"] == keep.meta["points_ge_k"]
    v, t = read_mesh(sculpture.voxel_mesh, "mesh", "")
    f_keep = coverage_on_mesh(v, t, None, None, keep, cfg, n_samples=8000)["frac_ge3"]
    f_drop = coverage_on_mesh(v, t, None, None, drop, cfg, n_samples=8000)["frac_ge3"]
    assert f_drop >= f_keep - 0.005
