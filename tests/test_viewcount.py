"""The independent view count used by compare's heat-maps: frustum, range, incidence,
occlusion."""

from __future__ import annotations

import numpy as np

from skyplan.config import CameraConfig
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.geometry.viewcount import view_counts
from skyplan.geometry.visibility import raycasting_scene
from tests.box_scene import _box


def _plane(half=20.0):
    v = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_view_counts_frustum_range_incidence_occlusion():
    cam = CameraConfig()
    pv, pt = _plane()
    grid = np.stack(np.meshgrid(np.linspace(-15, 15, 61), np.linspace(-15, 15, 61)), -1)
    pts = np.column_stack([grid.reshape(-1, 2), np.zeros(61 * 61)])
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))

    def count(pos, heading, pitch, scene_mesh, max_d=100.0, inc=60.0):
        return view_counts(pts, nrm, np.array([pos]), np.array([heading]), np.array([pitch]),
                           cam.fx_px, cam.fy_px, cam.width_px, cam.height_px, max_d, inc,
                           raycasting_scene(*scene_mesh))

    # nadir from 10 m, heading north: footprint W x H = 10.2 x 6.8 m, image height along y
    c = count((0, 0, 10), 0.0, -90.0, (pv, pt))
    w, h = cam.footprint_m(10.0)
    inside = (np.abs(pts[:, 0]) < w / 2 - 0.1) & (np.abs(pts[:, 1]) < h / 2 - 0.1)
    outside = (np.abs(pts[:, 0]) > w / 2 + 0.1) | (np.abs(pts[:, 1]) > h / 2 + 0.1)
    assert c[inside].min() == 1 and c[outside].max() == 0
    # range limit below the altitude: nothing seen
    assert count((0, 0, 10), 0.0, -90.0, (pv, pt), max_d=9.0).sum() == 0
    # a box between camera and ground hides what is under it
    bv, bt = _box((-1, -1, 4), (1, 1, 5))
    v = np.concatenate([pv, bv])
    t = np.concatenate([pt, bt + len(pv)])
    c2 = count((0, 0, 10), 0.0, -90.0, (v, t))
    under = (np.abs(pts[:, 0]) < 0.8) & (np.abs(pts[:, 1]) < 0.8)
    shadow = np.abs(pts[:, :2]).max(axis=1) <= 2.1  # box top at 5 m casts a 2 m half-square
    assert c2[under].max() == 0 and c2[inside & ~shadow].min() == 1
    # grazing view (incidence > 60 deg) is not counted, a 45 deg view is
    look = count((0, -10, 10 * np.tan(np.radians(20))), 0.0, -20.0, (pv, pt))
    assert look[np.hypot(pts[:, 0], pts[:, 1]) < 0.5].max() == 0
    look45 = count((0, -10, 10), 0.0, -45.0, (pv, pt))
    assert look45[np.hypot(pts[:, 0], pts[:, 1]) < 0.5].min() == 1


def test_mesh_samples_are_area_weighted():
    bv, bt = _box((0, 0, 0), (4, 1, 1))
    pts, tri, nrm, _ = sample_mesh_area(bv, bt, 20000, seed=1)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1)
    big = np.abs(nrm[:, 2]) > 0.9  # top + bottom: 8 m2 of 18 m2 total
    assert abs(big.mean() - 8 / 18) < 0.02
    _, tri2, _, _ = sample_mesh_area(bv, bt[:2], 500, seed=1)
    assert set(tri2) <= {0, 1}
