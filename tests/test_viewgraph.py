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


def test_bridge_on_a_graph_without_links_leaves_every_selected_view_apart():
    from skyplan.geometry.viewgraph import ViewGraph, bridge

    # four views, no links at all: no chain can exist, so nothing is added and each of the
    # three selected views is its own component (this raised on the empty weight array)
    z = np.zeros(0, np.int64)
    g = ViewGraph(4, z, z, z, z.astype(float), z.astype(float), z.astype(float))
    sel, left = bridge(g, np.array([0, 2, 3]), budget=10)
    assert sel.tolist() == [0, 2, 3] and left == 3
    pos = np.array([[0, 0, 0], [1, 0, 0], [5, 0, 0], [9, 0, 0]], float)
    sel, left = bridge(g, np.array([3, 0]), budget=10, positions=pos, min_spacing=2.0)
    assert sel.tolist() == [0, 3] and left == 2


def test_bridge_keeps_added_views_apart_from_chosen_ones():
    from skyplan.geometry.viewgraph import ViewGraph, bridge

    # chain 0-1-2-3 (0 and 3 selected); 4 is a second route 0-4-3. View 1 sits 0.3 m from
    # view 0: with a 1 m spacing the chain through 1 is refused, the one through 4 taken
    e = [(0, 1), (1, 2), (2, 3), (0, 4), (3, 4)]
    i, j = np.array(e).T
    w = np.array([5.0, 5.0, 5.0, 1.0, 1.0])
    g = ViewGraph(5, i, j, w.astype(int), 0 * w, w, w)
    pos = np.array([[0, 0, 0], [0.3, 0, 0], [2, 0, 0], [4, 0, 0], [2, 2, 0]], float)
    sel, left = bridge(g, np.array([0, 3]), budget=10)
    assert sel.tolist() == [0, 3, 4] and left == 1          # one view beats two (1-2)
    # make the chain through 1 the only one, then forbid it by spacing: nothing added
    e2 = [(0, 1), (1, 3)]
    i2, j2 = np.array(e2).T
    g2 = ViewGraph(5, i2, j2, np.ones(2, int), np.zeros(2), np.ones(2), np.ones(2))
    sel, left = bridge(g2, np.array([0, 3]), budget=10)
    assert sel.tolist() == [0, 1, 3] and left == 1
    sel, left = bridge(g2, np.array([0, 3]), budget=10, positions=pos, min_spacing=1.0)
    assert sel.tolist() == [0, 3] and left == 2
    # two candidates of one chain too close to each other: the chain is refused too
    e3 = [(0, 1), (1, 2), (2, 3)]
    i3, j3 = np.array(e3).T
    g3 = ViewGraph(4, i3, j3, np.ones(3, int), np.zeros(3), np.ones(3), np.ones(3))
    p3 = np.array([[0, 0, 0], [2, 0, 0], [2.5, 0, 0], [4, 0, 0]], float)
    assert bridge(g3, np.array([0, 3]), 10, p3, 1.0)[0].tolist() == [0, 3]
    assert bridge(g3, np.array([0, 3]), 10, p3, 0.4)[0].tolist() == [0, 1, 2, 3]


def test_interpolated_poses_hop_within_half_the_link_limits():
    from skyplan.geometry.viewgraph import LinkRule, interpolate_poses

    rule = LinkRule()
    pa = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])
    pb = np.array([[9.0, 0.0, 2.0], [1.0, 0.0, 0.0]])
    up = np.array([0.0, 0.0, 1.0])
    aa = np.array([up, [1.0, 0.0, 0.0]])
    ab = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    depth = np.array([3.0, 10.0])
    pos, ax, pair = interpolate_poses(pa, aa, pb, ab, depth, rule, max_steps=32)
    assert np.allclose(np.linalg.norm(ax, axis=1), 1.0)
    for p in (0, 1):
        m = pair == p
        chain_p = np.vstack([pa[p], pos[m], pb[p]])
        chain_a = np.vstack([aa[p], ax[m], ab[p]])
        hop = np.linalg.norm(np.diff(chain_p, axis=0), axis=1)
        ang = np.degrees(np.arccos(np.clip(np.einsum("nc,nc->n", chain_a[:-1], chain_a[1:]),
                                           -1, 1)))
        assert hop.max() <= 0.5 * rule.max_baseline_ratio * depth[p] + 1e-9
        assert ang.max() <= 0.5 * rule.max_axis_deg + 1e-9
        assert np.allclose(hop, hop[0]) and np.allclose(ang, ang[0])      # evenly spaced
    # pair 0: 9 m at 1.5 m a hop -> 6 hops (5 poses); 90 deg at 22.5 deg -> 4 hops
    assert (pair == 0).sum() == 5
    # pair 1: 1 m, same axis: one pose in the middle
    assert (pair == 1).sum() == 1 and np.allclose(pos[pair == 1], [[0.5, 0, 0]])
    # the axes lie on the great circle: in the x-z plane, rising from x to z
    assert np.allclose(ax[pair == 0][:, 1], 0.0)


def test_orbit_poses_keep_the_target_and_range_and_swing_towards_the_other_view():
    from skyplan.geometry.viewgraph import orbit_poses

    # target at the origin; camera a 10 m along -x, swinging towards b on +y (90 deg away)
    T = np.zeros((2, 3))
    pa = np.array([[-10.0, 0.0, 0.0], [0.0, 0.0, -4.0]])
    pb = np.array([[0.0, 30.0, 0.0], [0.0, 0.5, -4.0]])      # pair 1: b only 7.1 deg away
    pos, ax, pair = orbit_poses(T, pa, pb, 22.5, 2)
    assert pair.tolist() == [0, 0, 1]                         # never past b's direction
    r = np.linalg.norm(pos - T[pair], axis=1)
    assert np.allclose(r, np.linalg.norm(pa, axis=1)[pair])   # the range of a
    assert np.allclose(ax, -(pos - T[pair]) / r[:, None])     # aimed at the target
    ua = pa / np.linalg.norm(pa, axis=1)[:, None]
    ang = np.degrees(np.arccos(np.clip(np.einsum("nc,nc->n", (pos - T[pair]) / r[:, None],
                                                 ua[pair]), -1, 1)))
    assert np.allclose(ang, [22.5, 45.0, np.degrees(np.arctan2(0.5, 4.0))])
    assert np.allclose(pos[:2, 2], 0.0) and (pos[:2, 1] > 0).all()   # in the a-b plane
    # opposite directions (no unique circle) and a zero swing give no pose
    z = orbit_poses(T[:1], pa[:1], -pa[:1], 22.5, 2)[0]
    assert len(z) == 0 and len(orbit_poses(T[:1], pa[:1], 2 * pa[:1], 22.5, 2)[0]) == 0


def test_reach_labels_follow_the_whole_graph_from_each_selected_component():
    from skyplan.geometry.viewgraph import ViewGraph, reach_labels

    # selected: 0-1-2 (largest), 5, 8; candidates 3-4 hang off 5, 6 off 0, 7 alone, 9 off 8
    e = [(0, 1), (1, 2), (0, 6), (3, 5), (3, 4), (8, 9)]
    i, j = np.array(e).T
    ones = np.ones(len(e))
    g = ViewGraph(10, i, j, ones.astype(int), 0 * ones, ones, ones)
    chosen = np.isin(np.arange(10), [0, 1, 2, 5, 8])
    lab = reach_labels(g, chosen)
    assert lab.tolist() == [0, 0, 0, 1, 1, 1, 0, -1, 2, 2]


def test_anchor_pairs_in_chunks_equal_the_whole_matrix(monkeypatch):
    import skyplan.geometry.viewgraph as vg

    rng = np.random.default_rng(5)
    n = 300
    pos = rng.uniform(0, 40, (n, 3))
    ax = rng.normal(size=(n, 3))
    ax /= np.linalg.norm(ax, axis=1)[:, None]
    dep = rng.uniform(5, 10, n)
    lab = rng.integers(-1, 4, n)
    rule = vg.LinkRule()
    whole = vg.anchor_pairs(pos, ax, dep, lab, rule, 5)
    monkeypatch.setattr(vg, "ANCHOR_WORK", 7 * (lab == 0).sum())     # 7 rows a chunk
    parts = vg.anchor_pairs(pos, ax, dep, lab, rule, 5)
    assert all(np.array_equal(a, b) for a, b in zip(whole, parts, strict=True))
    # brute force: group 2's best pair
    g, m = np.flatnonzero(lab == 2), np.flatnonzero(lab == 0)
    cost = (np.linalg.norm(pos[g][:, None] - pos[m][None], axis=2)
            / (0.5 * (dep[g][:, None] + dep[m][None]))
            + np.degrees(np.arccos(np.clip(ax[g] @ ax[m].T, -1, 1))) / rule.max_axis_deg)
    k = np.unravel_index(np.argmin(cost), cost.shape)
    a, b = whole
    assert (a[5], b[5]) == (g[k[0]], m[k[1]])              # groups 1, 2, 3: 5 each
    assert np.all(lab[a] > 0) and np.all(lab[b] == 0) and len(a) == 15


def test_drop_covered_removes_only_components_whose_surface_keeps_k_views():
    from types import SimpleNamespace

    from skyplan.geometry.viewgraph import ViewGraph, drop_covered

    # selected: 0-1-2-3 (largest), 4 alone, 5-6 a pair, 7 alone; k = 2
    e = [(0, 1), (1, 2), (2, 3), (5, 6)]
    i, j = np.array(e).T
    ones = np.ones(len(e))
    g = ViewGraph(9, i, j, ones.astype(int), 0 * ones, ones, ones)
    # samples: 0 seen by 0, 1, 4 (4 adds nothing: 2 others); 1 seen by 2, 5 (5-6 is its
    # only second view); 2 seen by 3, 7, 1 (7 redundant); 3 seen by 6 only
    obs = SimpleNamespace(view=np.array([0, 1, 4, 2, 5, 3, 7, 1, 6]),
                          sample=np.array([0, 0, 0, 1, 1, 2, 2, 2, 3]))
    sel = np.array([0, 1, 2, 3, 4, 5, 6, 7])
    assert drop_covered(g, sel, obs, 0, 2).tolist() == [0, 1, 2, 3, 5, 6]
    # a view below n_fixed is never dropped; with k = 3 nothing is covered enough
    assert drop_covered(g, sel, obs, 5, 2).tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert drop_covered(g, sel, obs, 0, 3).tolist() == sel.tolist()
    # views 4 and 7 (alone each) see what 0 and 1 see: each drop counts against the next
    # (k = 3: only one of them can go, the one tried first: equal sizes, smaller view)
    obs2 = SimpleNamespace(view=np.array([0, 1, 4, 7]), sample=np.array([0, 0, 0, 0]))
    g2 = ViewGraph(9, np.array([0]), np.array([1]), np.ones(1, int), np.zeros(1), np.ones(1),
                   np.ones(1))
    assert drop_covered(g2, np.array([0, 1, 4, 7]), obs2, 0, 2).tolist() == [0, 1]
    assert drop_covered(g2, np.array([0, 1, 4, 7]), obs2, 0, 3).tolist() == [0, 1, 7]


def test_covisibility_in_chunks_equals_the_whole_product(monkeypatch):
    import skyplan.geometry.viewgraph as vg

    rng = np.random.default_rng(2)
    view = rng.integers(0, 40, 3000)
    sample = rng.integers(0, 300, 3000)
    whole = covisibility(view, sample, 40, 300)
    monkeypatch.setattr(vg, "COVIS_WORK", 50)
    parts = vg.covisibility(view, sample, 40, 300)
    for a, b in zip(whole, parts, strict=True):
        assert np.array_equal(a, b)
    # a keep rule thins each chunk exactly as a filter of the whole result would
    kept = vg.covisibility(view, sample, 40, 300, lambda i, j, s, per: s >= 3)
    m = whole[2] >= 3
    for a, b in zip(whole[:3], kept[:3], strict=True):
        assert np.array_equal(a[m], b)


@pytest.mark.parametrize("work", [20_000_000, 40])
def test_extended_graph_equals_the_rebuilt_one(monkeypatch, work):
    """Appending views in rounds gives the links of a rebuild of all views, in its order."""
    import skyplan.geometry.viewgraph as vg
    from skyplan.geometry.viewgraph import GraphBuilder, LinkRule, build

    monkeypatch.setattr(vg, "COVIS_WORK", work)
    rng = np.random.default_rng(3)
    n, ns = 90, 400
    cams = rng.uniform(-5, 5, (n, 3))
    axes = rng.normal(size=(n, 3)) + [0.0, 3.0, 0.0]
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    # each view sees a window of samples around its own centre (neighbours overlap)
    centre = rng.integers(0, ns, n)
    view = np.repeat(np.arange(n), 60)
    sample = (np.repeat(centre, 60) + rng.integers(-40, 40, len(view))) % ns
    rng_m = rng.uniform(2.0, 8.0, len(view))
    lax = LinkRule(0.0, 0.0, 180.0, 1e9, 0.0)
    for rule in (LinkRule(), lax, LinkRule(min_shared_m2=1.0, min_overlap=0.3)):
        gb = GraphBuilder(cams[:50], axes[:50], view[view < 50], sample[view < 50],
                          rng_m[view < 50], ns, rule, 0.2)
        for a, b in ((50, 51), (51, 70), (70, 90)):
            m = (view >= a) & (view < b)
            g = gb.extend(cams[a:b], axes[a:b], view[m] - a, sample[m], rng_m[m])
            m = view < b
            want = build(cams[:b], axes[:b], view[m], sample[m], rng_m[m], ns, rule, 0.2)
            assert g.n_views == want.n_views == b
            for x, y in zip((g.i, g.j, g.shared, g.axis_deg, g.baseline_m, g.weight),
                            (want.i, want.j, want.shared, want.axis_deg, want.baseline_m,
                             want.weight), strict=True):
                assert x.dtype == y.dtype and np.array_equal(x, y)
        # earlier views gained links to appended ones (rows re-formed in place)
        assert ((g.i < 50) & (g.j >= 50)).any() and ((g.i >= 50) & (g.j >= 50)).any()


def _bridge_reference(g, selected, budget, positions=None, min_spacing=0.0):
    """The rule of ``bridge`` from scratch per join: components, then a scipy Dijkstra over
    the whole graph from the largest one (the code ``bridge`` replaced)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from skyplan.geometry.viewgraph import induced

    n = g.n_views
    chosen = np.zeros(n, bool)
    chosen[selected] = True
    blocked = np.zeros(n, bool)

    def near(idx):
        if positions is None or min_spacing <= 0 or not len(idx):
            return np.zeros(n, bool)
        d = np.linalg.norm(positions[:, None] - positions[idx][None], axis=2)
        return (d < min_spacing).any(axis=1)

    blocked = near(np.flatnonzero(chosen)) & ~chosen
    rel = g.weight / g.weight.max()
    eps = np.r_[1e-3 * (2.0 - rel), 1e-3 * (2.0 - rel)]
    a, b = np.r_[g.i, g.j], np.r_[g.j, g.i]
    added = 0
    while True:
        lab, sizes = induced(g, chosen).components()
        sel = np.flatnonzero(chosen)
        if len(sizes) <= 1 or added >= budget:
            return sel, len(sizes)
        ok = ~blocked[b]
        G = coo_matrix(((np.where(chosen[b], 0.0, 1.0) + eps)[ok], (a[ok], b[ok])),
                       shape=(n, n)).tocsr()
        dist, pred = dijkstra(G, indices=sel[lab == 0], return_predecessors=True,
                              min_only=True)[:2]
        others = sel[lab > 0]
        reach = others[np.isfinite(dist[others])]
        if not len(reach):
            return sel, len(sizes)
        t, path = int(reach[np.lexsort((reach, dist[reach]))[0]]), []
        while t >= 0 and not (chosen[t] and lab[np.searchsorted(sel, t)] == 0):
            path.append(t)
            t = int(pred[t])
        new = np.array([v for v in path if not chosen[v]], np.int64)
        if added + len(new) > budget:
            return sel, len(sizes)
        if positions is not None and min_spacing > 0 and len(new) > 1:
            d = np.linalg.norm(positions[new][:, None] - positions[new][None], axis=2)
            clash = np.triu(d < min_spacing, 1)
            if clash.any():
                blocked[new[np.argwhere(clash)[0, 1]]] = True
                continue
        chosen[new] = True
        added += len(new)
        blocked |= near(new) & ~chosen


@pytest.mark.parametrize("seed", range(6))
def test_bridge_matches_the_from_scratch_rule_on_random_graphs(seed):
    from skyplan.geometry.viewgraph import ViewGraph, bridge

    # views scattered over a square, linked within 0.12 (random weights: no path-cost ties);
    # a few selected clusters far apart, so joins need chains, re-routes and, with a spacing,
    # blocked views whose shortest-path subtrees must be re-grown
    rng = np.random.default_rng(seed)
    pos = np.c_[rng.random((400, 2)), np.zeros(400)]
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    i, j = np.nonzero(np.triu(d < 0.12, 1))
    w = rng.uniform(1.0, 50.0, len(i))
    g = ViewGraph(400, i, j, w.astype(int), 0 * w, w, w)
    centres = rng.random((15, 2))
    sel = np.flatnonzero((np.linalg.norm(pos[:, None, :2] - centres[None], axis=2)
                          < 0.04).any(axis=1))
    assert len(sel) > 15
    for kw in ({}, {"positions": pos, "min_spacing": 0.06}, {"positions": pos,
                                                            "min_spacing": 0.08}):
        for budget in (3, 1000):
            got = bridge(g, sel, budget, **kw)
            ref = _bridge_reference(g, sel, budget, **kw)
            assert got[0].tolist() == ref[0].tolist() and got[1] == ref[1], (kw, budget)
