"""District scene, site partition into blocks, block workspaces, the one-workspace guard."""

from __future__ import annotations

import numpy as np
import pytest

from skyplan.config import SkyplanConfig, load_config, preset_path
from skyplan.errors import InputError
from skyplan.formats.blocks import read_blocks
from skyplan.geometry.blocks import partition, site_raster
from skyplan.geometry.target import in_target
from skyplan.scenes import load_scene
from skyplan.scenes.district import SHAPES, TILE_M, layout
from skyplan.sites import check_one_workspace
from skyplan.steps import blocks as blocks_step
from tests.site_fixtures import district_scene, make_site
from tests.util import run_cli


def test_builtin_district_size_and_shapes():
    tiles = layout()
    buildings = [b for t in tiles for b in t.buildings]
    assert len(buildings) >= 50
    lo = np.min([t.lo for t in tiles], axis=0)
    hi = np.max([t.hi for t in tiles], axis=0)
    assert np.prod(hi - lo) >= 0.5e6
    assert {b.shape for b in buildings} == set(SHAPES)
    assert sum(bool(t.courts) for t in tiles) >= 3
    # same seed, same layout
    assert [b.boxes for b in buildings] == [b.boxes for t in layout() for b in t.buildings]


def test_small_district_mesh_closed_labelled():
    s = district_scene(3, 2)
    t, v = s.triangles, s.vertices
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    assert len(np.unique(e, axis=0)) == len(e)  # every directed edge once: closed, oriented
    p = v[t]
    assert np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() > 0
    names = s.label_names
    present = {names[i] for i in np.unique(s.labels)}
    assert {"ground", "roof", "facade", "courtyard_facade", "overhang_underside",
            "column", "base"} <= present
    g = s.labels == names.index("ground")
    assert np.allclose(p[g][..., 2], 0.0)
    assert p[s.visible_mask()][..., 2].min() >= -1e-9
    # overhang undersides face down above the ground
    over = s.labels == names.index("overhang_underside")
    n = np.cross(p[over][:, 1] - p[over][:, 0], p[over][:, 2] - p[over][:, 0])
    assert np.all(n[:, 2] < 0) and p[over][..., 2].min() > 2.0


# (at 1 500 s, 1 275 s usable, the survey scan of the largest generated building alone —
# rings, outer rings, descents into its courtyard — is estimated at 1 317 s: no cut fits it)
@pytest.mark.parametrize("endurance", [3000.0, 1800.0])
def test_partition_follows_streets_and_fits(endurance):
    nx, ny = 4, 2
    s = district_scene(nx, ny)
    # the survey preset: its stage-1 estimate counts the descents and climbs it flies, so the
    # default's 3 m inspection scan of a district block would not fit one flight
    survey = load_config(preset_path("survey"))
    cfg = survey.model_copy(deep=True)
    cfg.drone.endurance_s = endurance
    r = site_raster(s.vertices, s.triangles, s.visible_mask(), cfg)
    truth = [b for t in layout(nx, ny) for b in t.buildings]
    assert r.building.max() == len(truth)  # every generated building found, none merged
    lo, hi = s.bounds
    regs = partition(r, lo[:2], hi[:2], cfg)
    assert len(regs) >= 2
    # footprints tile the site: areas add up and no two overlap
    area = sum(np.prod(g.hi - g.lo) for g in regs)
    assert area == pytest.approx(np.prod(hi[:2] - lo[:2]))
    for i, a in enumerate(regs):
        for b in regs[i + 1:]:
            assert np.any(np.minimum(a.hi, b.hi) - np.maximum(a.lo, b.lo) <= 1e-9)
    # every building lies wholly inside exactly one block; every block fits the endurance
    for b in truth:
        inside = [np.all(np.array(b.lo) >= g.lo) and np.all(np.array(b.hi) <= g.hi)
                  for g in regs]
        assert sum(inside) == 1
    assert all(g.fits and not g.cuts_building for g in regs)
    assert all(max(g.stage1_s, g.stage2_s) <= cfg.drone.usable_s for g in regs)
    if endurance < 3000:
        assert len(regs) > len(partition(r, lo[:2], hi[:2], survey))


def test_blocks_step_writes_block_workspaces(tmp_path):
    ws = make_site(tmp_path / "site", district_scene(2, 1),
                   {"planning": {"gsd_m": 0.015}, "drone": {"endurance_s": 1500.0}})
    res = blocks_step.run(ws)
    sb = read_blocks(ws.blocks_index)
    assert len(sb.blocks) == len(res.blocks.blocks) >= 2
    site = load_scene(ws)
    total = 0
    for b in sb.blocks:
        bws = ws.block(b.id)
        cfg = bws.load_config()
        sc = load_scene(bws)
        total += len(sc.triangles)
        c = sc.vertices[sc.triangles].mean(axis=1)[:, :2]
        assert np.all(c >= np.array(b.crop_min) - 1e-9) and np.all(c < b.crop_max)
        for d in cfg.fleet.drones:  # airports on open ground inside the block
            assert b.owns(np.array(d.airport[:2]))[0]
            assert d.airport == b.airports[d.id]
        assert cfg.planning == ws.load_config().planning
    assert total >= len(site.triangles)  # the overlaps repeat triangles, none is lost
    before = {p: p.read_bytes() for p in sorted(ws.blocks_dir.rglob("*")) if p.is_file()
              and "manifests" not in p.parts}
    again = blocks_step.run(ws)
    assert again.written == [] and len(again.kept) == len(sb.blocks)
    after = {p: p.read_bytes() for p in sorted(ws.blocks_dir.rglob("*")) if p.is_file()
             and "manifests" not in p.parts}
    assert before == after


def test_too_big_site_refused_early(tmp_path):
    cfg = SkyplanConfig()
    lo, hi = np.array([-500.0, -500, 0]), np.array([500.0, 500, 40])
    with pytest.raises(InputError, match="skyplan blocks"):
        check_one_workspace(lo, hi, cfg, "scene")
    check_one_workspace(lo / 10, hi / 10, cfg, "scene")  # a 100 m block passes
    ws = make_site(tmp_path / "site", district_scene(2, 1),
                   {"fuse": {"max_grid_voxels": 100000}})
    r = run_cli("scan", ws.root)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "too big for one workspace" in r.stderr and "skyplan blocks" in r.stderr
    assert not ws.scan_dir.exists()
    assert TILE_M[0] * 2 <= 200


def test_every_point_has_exactly_one_owner(tmp_path):
    ws = make_site(tmp_path / "site", district_scene(2, 1),
                   {"planning": {"gsd_m": 0.015}, "drone": {"endurance_s": 1500.0}})
    blocks_step.run(ws)
    sb = read_blocks(ws.blocks_index)
    lo, hi = np.array(sb.site["bounds_min"]), np.array(sb.site["bounds_max"])
    rng = np.random.default_rng(0)
    pts = rng.uniform(lo - 20, hi + 20, (5000, 2))
    # points on every footprint edge and corner too
    edges = np.array([c for b in sb.blocks for c in b.footprint])
    pts = np.concatenate([pts, edges])
    owner = sb.owner(pts)
    hits = np.array([b.owns(np.clip(pts, lo, np.nextafter(hi, -np.inf))) for b in sb.blocks])
    assert np.all(hits.sum(axis=0) == 1)
    assert np.array_equal(owner, hits.argmax(axis=0))
    # each block plans exactly the points it owns among those its workspace holds
    for k, b in enumerate(sb.blocks):
        mine = np.all((pts >= b.crop_min) & (pts <= b.crop_max), axis=1)
        got = in_target(pts[mine], ws.block(b.id).load_config())
        assert np.array_equal(got, owner[mine] == k)


def test_blocks_on_an_imported_site_mesh(tmp_path):
    """A site given as a plain mesh file (no labels, no ground region) is cut the same way."""
    import open3d as o3d

    from skyplan.scenes import get_scene

    s = district_scene(2, 1)
    path = tmp_path / "site.ply"
    o3d.io.write_triangle_mesh(str(path), s.to_legacy())
    imported = get_scene(path)
    assert imported.label_names == ["surface"]
    ws = make_site(tmp_path / "site", imported,
                   {"preset": "survey", "drone": {"endurance_s": 1500.0}})
    sb = blocks_step.run(ws).blocks
    assert sb.site["buildings"] == sum(len(t.buildings) for t in layout(2, 1))
    assert sb.site["ground_z"] == pytest.approx(0.5, abs=0.01)  # re-centred: slab bottom at 0
    assert len(sb.blocks) >= 2 and all(b.fits and not b.cuts_building for b in sb.blocks)
    for b in sb.blocks:
        assert load_scene(ws.block(b.id)).label_names == ["surface"]
