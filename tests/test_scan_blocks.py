"""The scan path on generated district blocks: its stage-1 estimate, thinned descents, clearance."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from skyplan.config import SkyplanConfig
from skyplan.formats.blocks import read_blocks
from skyplan.geometry.blocks import estimate_stages, site_raster
from skyplan.geometry.explore import plan_path
from skyplan.geometry.raycast import DepthRenderer
from skyplan.scenes import load_scene
from skyplan.steps import blocks as blocks_step
from tests.site_fixtures import district_scene, make_site

SURVEY = {"planning": {"gsd_m": 0.015, "voxel_size_m": 0.25, "occupancy_voxel_m": 0.5},
          "scan": {"spacing_m": 6.0, "ring_step_m": 6.0, "outer_offset_m": 30.0},
          "viewpoints": {"max_distance_m": 60.0}, "drone": {"endurance_s": 1500.0}}


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    ws = make_site(tmp_path_factory.mktemp("scanblocks") / "site", district_scene(2, 1), SURVEY)
    blocks_step.run(ws)
    return ws


def _blocks(ws):
    scene = load_scene(ws)
    for b in read_blocks(ws.blocks_index).blocks:
        bws = ws.block(b.id)
        yield b, bws, load_scene(bws), scene


def _dense(path: np.ndarray, step: float) -> np.ndarray:
    seg = np.diff(path, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(int))
    return np.concatenate([path[i] + seg[i] * np.linspace(0, 1, k, endpoint=False)[:, None]
                           for i, k in enumerate(n)] + [path[-1:]])


@pytest.mark.parametrize("spacing", [None, 15.0])
def test_stage1_estimate_matches_the_flown_path(site, spacing):
    """blocks' stage-1 estimate (from the coarse site raster, descents and climbs included)
    is within 15 % of the length of the path the block's scan actually plans."""
    scene = load_scene(site)
    base = site.load_config()
    r = site_raster(scene.vertices, scene.triangles, scene.visible_mask(), base)
    ratios = []
    for b, bws, bscene, _ in _blocks(site):
        cfg = bws.load_config()
        cfg.scan.descent_spacing_m = spacing
        cfg.blocks = base.blocks
        lo, hi = bscene.object_bounds()
        path = plan_path(DepthRenderer(bscene.vertices, bscene.triangles), lo, hi, cfg)
        t1, _ = estimate_stages(r, np.array(b.bounds_min), np.array(b.bounds_max), cfg)
        real = path.length_m / cfg.drone.speed_mps + cfg.drone.takeoff_landing_s
        ratios.append(real / t1)
    assert len(ratios) >= 2
    assert np.all(np.abs(np.array(ratios) - 1.0) < 0.15), ratios


def test_thinned_descents_spaced_cover_and_keep_clearance(site):
    """With scan.descent_spacing_m, descent columns are that far apart, every open column of
    the full path lies within that distance of one, and the flown polyline keeps the safety
    distance from the ground-truth mesh (independent dense check with Open3D)."""
    def columns(p):
        k = np.array(p.kind) == "descent"
        return np.unique(np.round(p.positions[k, :2], 6), axis=0)

    s = 15.0
    cands = []
    for _, bws, bscene, _ in _blocks(site):
        cfg = bws.load_config()
        lo, hi = bscene.object_bounds()
        geo = DepthRenderer(bscene.vertices, bscene.triangles)
        p = plan_path(geo, lo, hi, cfg)
        cands.append((len(columns(p)), p, cfg, bscene, geo, lo, hi))
    _, full, cfg, bscene, geo, lo, hi = max(cands, key=lambda c: c[0])  # most descents
    cfg.scan.descent_spacing_m = s
    thin = plan_path(geo, lo, hi, cfg)
    cf, ct = columns(full), columns(thin)
    assert 0 < len(ct) < len(cf)
    dd = np.hypot(*(ct[:, None] - ct[None]).transpose(2, 0, 1))
    assert dd[~np.eye(len(ct), dtype=bool)].min() >= s - 1e-6
    near = np.hypot(*(cf[:, None] - ct[None]).transpose(2, 0, 1)).min(axis=1)
    assert near.max() < s
    assert thin.length_m < full.length_m
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(bscene.vertices.astype(np.float32)),
                     o3d.core.Tensor(bscene.triangles.astype(np.uint32)))
    d = rc.compute_distance(o3d.core.Tensor(_dense(thin.positions, 0.05).astype(np.float32)))
    assert d.numpy().min() >= cfg.drone.safety_distance_m
    poses = thin.positions[thin.render]
    dp = rc.compute_distance(o3d.core.Tensor(poses.astype(np.float32))).numpy()
    assert dp.min() >= cfg.drone.safety_distance_m + cfg.scan.clearance_margin_m - 1e-3


def test_descent_spacing_default_and_validation():
    assert SkyplanConfig().scan.descent_spacing_m is None
    with pytest.raises(ValueError):
        SkyplanConfig(scan={"descent_spacing_m": 0.0})
