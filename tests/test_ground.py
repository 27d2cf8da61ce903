"""The ground told from the fused map (``viewpoints.targets: structure``), on synthetic clouds
whose every point is known to be ground or structure."""

from __future__ import annotations

import numpy as np

from skyplan.geometry.ground import ground_mask


def _grid(x0, x1, y0, y1, step):
    x, y = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return x.ravel(), y.ravel()


def _box(lo, hi, step, rng):
    """Points and outward normals of a box's four walls and top (no bottom)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    pts, nrm = [], []
    for axis, val, sign in ((0, x0, -1), (0, x1, 1), (1, y0, -1), (1, y1, 1)):
        a, z = _grid(y0 if axis == 0 else x0, y1 if axis == 0 else x1, z0, z1, step)
        p = np.zeros((len(a), 3))
        p[:, axis], p[:, 1 - axis], p[:, 2] = val, a, z
        n = np.zeros_like(p)
        n[:, axis] = sign
        pts.append(p)
        nrm.append(n)
    x, y = _grid(x0, x1, y0, y1, step)
    pts.append(np.c_[x, y, np.full(len(x), z1)])
    nrm.append(np.tile([0.0, 0.0, 1.0], (len(x), 1)))
    p, n = np.concatenate(pts), np.concatenate(nrm)
    return p + rng.normal(0, 0.01, p.shape), n


def _scene(slope=0.0):
    """Ground (sloped by ``slope`` in x) with a 6 m block, a 9 m ring building around a
    walled-in yard, a 3 m x 3 m plinth 0.8 m high and a 2 m wall; returns points, normals
    and the truth (True = ground). Each solid stands on the highest ground under it."""
    rng = np.random.default_rng(3)
    x, y = _grid(-30, 30, -30, 30, 0.25)
    solids = [((-20, -5), (-10, 5), 6.0), ((-4, 14), (-1, 17), 0.8),
              ((-2, -25), (-1.6, -15), 2.0)]
    inside = np.zeros(len(x), bool)
    for (a0, b0), (a1, b1), _ in [*solids, ((5, -10), (25, 10), 0.0)]:
        inside |= (x > a0) & (x < a1) & (y > b0) & (y < b1)
    yard = (x > 9) & (x < 21) & (y > -6) & (y < 6)
    keep = ~inside | yard
    g = np.c_[x[keep], y[keep], slope * x[keep]]
    g[:, 2] += rng.normal(0, 0.01, len(g))
    gn = np.tile([-slope, 0.0, 1.0], (len(g), 1)) / np.hypot(slope, 1.0)
    parts = [(g, gn, True)]
    for (a0, b0), (a1, b1), h in solids:
        p, n = _box((a0, b0, slope * a1), (a1, b1, slope * a1 + h), 0.25, rng)
        parts.append((p, n, False))
    # the ring building: outer box less the yard (walls both sides, roof over the ring)
    p, n = _box((5, -10, slope * 25), (25, 10, slope * 25 + 9.0), 0.25, rng)
    ring = ~((p[:, 0] > 9) & (p[:, 0] < 21) & (p[:, 1] > -6) & (p[:, 1] < 6))
    parts.append((p[ring], n[ring], False))
    q, qn = _box((9, -6, slope * 21), (21, 6, slope * 25 + 9.0), 0.25, rng)
    wall = qn[:, 2] == 0
    parts.append((q[wall], -qn[wall], False))         # the yard's facades face inwards
    pts = np.concatenate([p_ for p_, _, _ in parts])
    nrm = np.concatenate([n_ for _, n_, _ in parts])
    truth = np.concatenate([np.full(len(p_), t) for p_, _, t in parts])
    return pts, nrm, truth


def test_flat_site_ground_is_exactly_the_terrain():
    pts, nrm, truth = _scene()
    g = ground_mask(pts, nrm, cell=1.0, step=0.5, height=0.3)
    # the walls' lowest 0.3 m face sideways: structure; nothing of the roofs, plinth and wall
    # tops is ground; the walled-in yard is
    assert not g[~truth].any()
    assert g[truth].mean() == 1.0


def test_sloped_site_and_below_terrain_points():
    pts, nrm, truth = _scene(slope=0.08)               # 4.6° across 60 m: 4.8 m of relief
    g = ground_mask(pts, nrm, cell=1.0, step=0.5, height=0.3)
    assert not g[~truth].any()
    assert g[truth].mean() == 1.0
    # a slab rim more than `height` below the terrain (side-facing, 0.4 m under the ground's
    # edge) is ground
    rim = np.c_[np.full(20, 30.0), np.linspace(-5, 5, 20), np.full(20, 0.08 * 30 - 0.4)]
    rn = np.tile([1.0, 0.0, 0.0], (20, 1))
    g2 = ground_mask(np.r_[pts, rim], np.r_[nrm, rn], cell=1.0, step=0.5, height=0.3)
    assert g2[len(pts):].all()


def test_the_step_decides_whether_a_plinth_is_ground():
    pts, nrm, truth = _scene()
    top = ((pts[:, 2] > 0.7) & (pts[:, 0] > -4.1) & (pts[:, 0] < -0.9) & (pts[:, 1] > 13.9)
           & (pts[:, 1] < 17.1) & (nrm[:, 2] > 0.9))
    assert top.sum() > 100
    assert not ground_mask(pts, nrm, 1.0, 0.5, 0.3)[top].any()
    # a step above its 0.8 m joins the plinth's inner cells (no ground point in them) to the
    # terrain surface; its rim cells hold ground points too, so its top there stays structure
    g = ground_mask(pts, nrm, 1.0, 1.0, 0.3)
    inner = top & (pts[:, 0] >= -3) & (pts[:, 0] < -1) & (pts[:, 1] >= 15) & (pts[:, 1] < 17)
    assert g[inner].all() and not g[top & ~inner].any()


def test_no_up_facing_points_means_no_ground():
    pts = np.random.default_rng(0).normal(size=(50, 3))
    nrm = np.tile([1.0, 0.0, 0.0], (50, 1))
    assert not ground_mask(pts, nrm, 1.0, 0.5, 0.3).any()
