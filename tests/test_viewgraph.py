"""The view graph on a flat wall with cameras whose footprints overlap by known amounts."""

from __future__ import annotations

import numpy as np
import pytest

from skyplan.config import SkyplanConfig
from skyplan.formats.viewpoints import Viewpoint, ViewpointSet
from skyplan.geometry.viewgraph import covisibility, view_graph

STEP = 0.2  # sample grid on the wall


def _wall():
    """The plane y = 0 facing -y, samples every STEP over x in [-40, 40], z in [-15, 15]."""
    x, z = np.meshgrid(np.arange(-40, 40, STEP) + STEP / 2, np.arange(-15, 15, STEP) + STEP / 2)
    pts = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    return pts, np.tile([0.0, -1.0, 0.0], (len(pts), 1))


def _set(cfg, cams):
    vps = [Viewpoint(id=10 + k, position=(x, -d, 0.0), yaw_deg=yaw, pitch_deg=0.0,
                     target=(x, 0.0, 0.0), distance_m=d, gsd_m=cfg.camera.gsd_at(d))
           for k, (x, d, yaw) in enumerate(cams)]
    return ViewpointSet(camera=cfg.camera, viewpoints=vps)


def test_links_follow_overlap_axis_angle_and_baseline():
    cfg = SkyplanConfig()
    d = cfg.camera.distance_for_gsd(cfg.planning.gsd_m)
    fw, fh = cfg.camera.footprint_m(d)
    pts, nrm = _wall()
    cams = [(0.0, d, 0.0),              # 0
            (0.5 * fw, d, 0.0),         # 1: half a footprint on -> 50 % overlap with 0
            (1.05 * fw, d, 0.0),        # 2: no overlap with 0, 45 % with 1
            (35.0, d, 0.0),             # 3: far off: isolated
            (0.0, d, 60.0),             # 4: at 0, turned 60 deg: axes too far apart for 0
            (0.5 * fw, d, 8.0)]         # 5: at 1, turned 8 deg: no baseline to 1
    vs = _set(cfg, cams)
    g = view_graph(vs, pts, nrm, cfg, STEP * STEP)
    links = {(int(a), int(b)): e for e, (a, b) in enumerate(zip(g.i, g.j, strict=True))}
    assert (0, 1) in links and (1, 2) in links
    assert (0, 2) not in links and (0, 4) not in links and (1, 5) not in links
    assert not any(3 in k for k in links)
    # shared samples of 0 and 1: the half-footprint strip, counted on the sample grid
    want = (0.5 * fw / STEP) * (fh / STEP)
    assert g.shared[links[(0, 1)]] == pytest.approx(want, rel=0.05)
    assert g.axis_deg[links[(0, 1)]] == pytest.approx(0.0, abs=1e-6)
    assert g.baseline_m[links[(0, 1)]] == pytest.approx(0.5 * fw)
    lab, sizes = g.components()
    assert lab[3] != lab[0] and sizes[-1] == 1 and lab[0] == 0
    # ids map through, heaviest link first
    edges = g.edges(vs.ids)
    assert all(a >= 10 and b >= 10 for a, b, _ in edges)
    w = [e[2] for e in edges]
    assert w == sorted(w, reverse=True)
    s = g.summary(vs.ids)
    assert s["components"] == len(sizes) and s["isolated_views"] >= 1
    assert 13 in s["small_component_views"]
    # the lightest edge of the spanning tree is the weakest link
    assert s["weakest_links"][0]["weight"] == pytest.approx(
        min(lk["weight"] for lk in s["weakest_links"]))


def test_covisibility_counts_against_brute_force():
    rng = np.random.default_rng(1)
    view = rng.integers(0, 6, 400)
    sample = rng.integers(0, 50, 400)
    i, j, shared, per = covisibility(view, sample, 6, 50)
    sets = [set(sample[view == v]) for v in range(6)]
    got = {(int(a), int(b)): int(c) for a, b, c in zip(i, j, shared, strict=True)}
    for a in range(6):
        assert per[a] == len(sets[a])
        for b in range(a + 1, 6):
            assert got.get((a, b), 0) == len(sets[a] & sets[b])


def test_bridge_adds_the_cheapest_chain_between_components():
    from skyplan.geometry.viewgraph import ViewGraph, bridge

    # views 0-1-2 and 5-6 selected; 2-3-4-5 is a chain of candidates, 0-7-8-9-6 a longer one
    e = [(0, 1), (1, 2), (5, 6), (2, 3), (3, 4), (4, 5), (0, 7), (7, 8), (8, 9), (9, 6),
         (10, 11)]
    i, j = np.array(e).T
    ones = np.ones(len(e))
    g = ViewGraph(12, i, j, ones.astype(int), 0 * ones, ones, ones)
    sel, left = bridge(g, np.array([0, 1, 2, 5, 6]), budget=10)
    assert sel.tolist() == [0, 1, 2, 3, 4, 5, 6] and left == 1
    # not enough budget for the two views of the chain: nothing added, two components left
    sel, left = bridge(g, np.array([0, 1, 2, 5, 6]), budget=1)
    assert sel.tolist() == [0, 1, 2, 5, 6] and left == 2
    # an island no chain reaches stays apart
    sel, left = bridge(g, np.array([0, 1, 2, 10]), budget=10)
    assert sel.tolist() == [0, 1, 2, 10] and left == 2
