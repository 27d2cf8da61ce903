"""`scanner.depth: stereo`: rendered binocular pairs matched by OpenCV SGBM give the true depth
of textured surfaces within the stereo error, with holes instead of guesses where matching fails."""

from __future__ import annotations

import numpy as np
import pytest

from skyplan.config import SkyplanConfig
from skyplan.geometry.raycast import DepthRenderer, cube_face_K, cube_face_poses
from skyplan.geometry.stereo import StereoMatcher, match_factor
from skyplan.scenes import Scene


def wall_scene(x: float) -> Scene:
    """A 40 m x 40 m wall at x = ``x`` facing -x, and a floor far below (out of range)."""
    v = np.array([[x, -20, -20], [x, 20, -20], [x, 20, 20], [x, -20, 20]], float)
    t = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    return Scene(name="wall", vertices=v, triangles=t, labels=np.zeros(2, np.int32),
                 label_names=["surface"], texture_seed=3)


@pytest.mark.parametrize("dist", [2.0, 5.0])
def test_stereo_matches_a_textured_wall(dist):
    cfg = SkyplanConfig()
    cfg.scanner.face_resolution_px = 16
    cfg.scanner.stereo_match_px = 320
    cfg.scanner.depth = "stereo"
    scene = wall_scene(dist)
    m = StereoMatcher(scene.vertices, scene.triangles, scene.texture_seed, cfg.scanner)
    assert m.k == match_factor(cfg.scanner) == 20
    T = cube_face_poses(np.zeros(3), 90.0)[:1]  # heading east: facing the wall
    z, _ = DepthRenderer(scene.vertices, scene.triangles).render(cube_face_K(16), T, 16, 16)
    d, nr = m.measure(T, z)
    assert not nr.any()
    ok = d[0] > 0
    assert ok.mean() > 0.8  # textured: nearly everything matches
    err = d[0][ok] - z[0][ok]
    # within half a pixel of disparity (SGBM's sub-pixel fit locks towards whole pixels):
    # dz = z^2 / (f b) * 0.5
    half_px = dist ** 2 / (m.f * cfg.scanner.baseline_m) * 0.5
    assert np.median(np.abs(err)) < half_px
    assert np.quantile(np.abs(err), 0.9) < 2 * half_px


def test_stereo_range_limits_and_sky():
    cfg = SkyplanConfig()
    cfg.scanner.face_resolution_px = 16
    cfg.scanner.stereo_match_px = 320
    scene = wall_scene(20.0)  # beyond max range: no returns, no depths
    m = StereoMatcher(scene.vertices, scene.triangles, scene.texture_seed, cfg.scanner)
    T = cube_face_poses(np.zeros(3), 90.0)[:2]  # the wall, and north (sky)
    z, _ = DepthRenderer(scene.vertices, scene.triangles).render(cube_face_K(16), T, 16, 16)
    d, nr = m.measure(T, z)
    assert np.all(d == 0) and nr[1].all() and nr[0].all()
