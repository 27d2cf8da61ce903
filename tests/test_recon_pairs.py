"""View-graph image pairing (skyplan.recon.pairs) on an analytic scene: a ground square seen
by a nadir grid. Ground truth: two nadir photos at height h with half-footprint a see common
ground exactly when their centres are less than 2a apart in x and in y."""

from __future__ import annotations

import numpy as np

from skyplan.formats.images import PoseRecord
from skyplan.geometry.angles import world_T_cam
from skyplan.geometry.viewgraph import LinkRule
from skyplan.recon.pairs import cross_group_pairs, plan_pairs


def _poses(xy: np.ndarray, h: float, f: float, w: int) -> list[PoseRecord]:
    K = np.array([[f, 0, w / 2], [0, f, w / 2], [0, 0, 1.0]])
    return [PoseRecord(image=f"{k:03d}.jpg", viewpoint_id=k, drone="A", sortie=1,
                       world_T_cam=world_T_cam(np.array([x, y, h]), 0.0, -90.0), K=K,
                       width=w, height=w) for k, (x, y) in enumerate(xy)]


def test_pairs_follow_shared_ground_and_join_groups():
    v = np.array([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]], float)
    t = np.array([[0, 1, 2], [0, 2, 3]])
    h, f, w = 10.0, 200.0, 200            # half footprint a = h * (w/2) / f = 5 m
    gx, gy = np.meshgrid(np.arange(-12.0, 13.0, 4.0), np.arange(-12.0, 13.0, 4.0))
    xy = np.stack([gx.ravel(), gy.ravel()], 1)
    poses = _poses(xy, h, f, w)
    plan = plan_pairs(poses, v, t, LinkRule(), neighbors=4, bridge_neighbors=2,
                      n_samples=20000, max_range_m=30.0, max_incidence_deg=80.0, seed=0)
    a = 5.0
    d = np.abs(xy[plan.pairs[:, 0]] - xy[plan.pairs[:, 1]])
    assert len(plan.pairs) > 0
    assert np.all((d[:, 0] < 2 * a) & (d[:, 1] < 2 * a))   # every pair shares ground
    assert np.all(plan.pairs[:, 0] < plan.pairs[:, 1])
    assert plan.stats["pair_graph_components"] == 1
    deg = np.bincount(plan.pairs.ravel(), minlength=len(poses))
    assert deg.min() >= 4                                   # every photo has its partners
    # the heaviest links, the grid's 4-neighbours (60 % shared ground), are all matched
    have = {tuple(p) for p in plan.pairs.tolist()}
    dd = np.abs(xy[:, None] - xy[None]).sum(-1)
    four = {(i, j) for i, j in zip(*np.nonzero(np.isclose(dd, 4.0)), strict=True) if i < j}
    assert four <= have
    again = plan_pairs(poses, v, t, LinkRule(), 4, 2, 20000, 30.0, 80.0, 0)
    assert np.array_equal(again.pairs, plan.pairs)          # deterministic


def test_cross_group_pairs_link_only_other_groups_that_share_ground():
    """Grid split into a west and an east group: every rematch pair crosses the split and
    shares ground; the photos at the border get their ``k`` best partners (the nearest)."""
    v = np.array([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]], float)
    t = np.array([[0, 1, 2], [0, 2, 3]])
    h, f, w = 10.0, 200.0, 200            # half footprint 5 m
    gx, gy = np.meshgrid(np.arange(-12.0, 13.0, 4.0), np.arange(-12.0, 13.0, 4.0))
    xy = np.stack([gx.ravel(), gy.ravel()], 1)
    poses = _poses(xy, h, f, w)
    label = (xy[:, 0] > 0).astype(int)
    idx = cross_group_pairs(poses, v, t, label, neighbors=2, max_axis_deg=60.0,
                            n_samples=20000, max_range_m=30.0, max_incidence_deg=80.0, seed=0)
    assert len(idx) > 0 and np.all(idx[:, 0] < idx[:, 1])
    assert np.all(label[idx[:, 0]] != label[idx[:, 1]])
    d = np.abs(xy[idx[:, 0]] - xy[idx[:, 1]])
    assert np.all((d[:, 0] < 10.0) & (d[:, 1] < 10.0))
    # x = 0 photos (west group) pair with their east neighbour at the same y (60 % overlap)
    have = {tuple(p) for p in idx.tolist()}
    for k in np.nonzero(xy[:, 0] == 0)[0]:
        e = int(np.nonzero((xy[:, 0] == 4) & (xy[:, 1] == xy[k, 1]))[0][0])
        assert (min(k, e), max(k, e)) in have
    # a photo far from the split (x = -12, 16 m from the nearest east photo) has none
    far = set(np.nonzero(xy[:, 0] == -12)[0].tolist())
    assert not far & set(idx.ravel().tolist())
    tilted = cross_group_pairs(poses, v, t, label, 2, 1e-3, 20000, 30.0, 80.0, 0)
    assert len(tilted) == len(idx)      # nadir photos: axes parallel, any limit keeps them


def test_partners_pick_best_overlap_from_sources_to_targets():
    """Photos 0 and 4 look for partners among 1, 2, 3. Overlaps (shared / smaller count):
    0-1 1.0, 0-2 0.5, 0-3 0.3 (but 3 looks 90° aside), 2-4 1.0; 1-2 is target-target and
    never a pair."""
    from skyplan.recon.pairs import Covisibility

    seen = {0: range(0, 10), 1: range(0, 10), 2: [*range(0, 5), *range(20, 30)],
            3: [*range(0, 3), *range(30, 41)], 4: range(20, 30)}
    view = np.concatenate([np.full(len(s), v) for v, s in seen.items()])
    sample = np.concatenate([np.asarray(list(s)) for s in seen.values()])
    axes = np.array([[0, 0, -1.0]] * 5)
    axes[3] = [1.0, 0, 0]
    cov = Covisibility.of(view, sample, 41, axes)
    src = np.array([1, 0, 0, 0, 1], bool)
    assert cov.partners(src, ~src, 1, 60.0).tolist() == [[0, 1], [2, 4]]
    assert cov.partners(src, ~src, 2, 60.0).tolist() == [[0, 1], [0, 2], [2, 4]]
    assert cov.partners(src, ~src, 5, 100.0).tolist() == [[0, 1], [0, 2], [0, 3], [2, 4]]
    assert cov.partners(src, ~src, 0, 60.0).shape == (0, 2)
