"""clear_before (Embree any-hit groups) against the closest-hit cast and analytic distances."""

from __future__ import annotations

import numpy as np

import tests.voxel_fixtures as vf
from skyplan.geometry.visibility import clear_before, first_hit, raycasting_scene


def _rays(n: int, seed: int):
    rng = np.random.default_rng(seed)
    o = np.c_[rng.uniform(-30, 30, (n, 2)), rng.uniform(0.5, 20.0, n)]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return o, d, rng


def test_clear_before_matches_the_analytic_plane_distance():
    # ground plane z = 0 only: a downward ray from height h hits at t = h / -d_z
    v, t = vf.ground(100.0)
    scene = raycasting_scene(v, t)
    o, d, rng = _rays(20000, 0)
    t_true = np.where(d[:, 2] < 0, o[:, 2] / np.maximum(-d[:, 2], 1e-300), np.inf)
    at = o + np.where(np.isfinite(t_true), t_true, 0.0)[:, None] * d
    reach = np.abs(at[:, :2]).max(axis=1)
    t_true[reach > 100.0] = np.inf                                 # past the plane's edge
    # limits around the true distance (both sides, some within 1e-4 of it), some <= 0
    lim = np.where(np.isfinite(t_true), t_true, 10.0) * rng.choice(
        [0.5, 0.9999, 1.0001, 2.0], len(o)) + rng.choice([0.0, -100.0], len(o), p=[0.95, 0.05])
    got = clear_before(scene, o, d, lim, 0.025)
    # away from float32 rounding of the distance and of the plane's edge
    far = (np.abs(t_true - lim) > 1e-5 * np.abs(lim) + 1e-6) & (np.abs(reach - 100.0) > 0.1)
    assert far.sum() > 19000 and np.isfinite(t_true).sum() > 5000
    np.testing.assert_array_equal(got[far], (t_true >= lim)[far])
    assert got[lim <= 0].all()


def test_clear_before_is_exactly_the_first_hit_test_on_boxes():
    mesh = vf.merge(vf.box((-10, -10, 0), (-2, -2, 12)), vf.box((3, -8, 0), (9, 5, 6)),
                    vf.box((-6, 4, 0), (0, 12, 9)), vf.ground(40.0))
    scene = raycasting_scene(*mesh)
    o, d, rng = _rays(60000, 1)
    hit = first_hit(scene, o, d)
    # limits spread over [0, 40] and others just before / at / after each ray's own hit
    near = np.where(np.isfinite(hit), hit, 5.0)
    lim = np.where(rng.random(len(o)) < 0.5, rng.uniform(0, 40, len(o)),
                   near + rng.choice([-1e-4, 0.0, 1e-7, 1e-4, 0.01], len(o)))
    for width in (0.025, 0.5, 0.0):
        got = clear_before(scene, o, d, lim, width)
        np.testing.assert_array_equal(got, hit >= lim)
    assert 0.2 < (hit >= lim).mean() < 0.8
