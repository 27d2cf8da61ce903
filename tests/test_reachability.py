"""Every planned viewpoint is reachable from the fleet's airports through safe space."""

from __future__ import annotations

import numpy as np
import pytest

import tests.voxel_fixtures as vf
from skyplan.formats.voxels import read_voxel_map
from skyplan.geometry.paths import FreeSpace
from skyplan.steps import viewpoints as vp
from tests.test_viewpoints import coarse_cfg, make_ws

# a sealed hall: four 0.6 m walls and a roof around a 18.8 m x 18.8 m x 10 m free pocket
T = 0.6
HALL = [vf.box((-10, -10, 0), (10, -10 + T, 10)), vf.box((-10, 10 - T, 0), (10, 10, 10)),
        vf.box((-10, -10 + T, 0), (-10 + T, 10 - T, 10)),
        vf.box((10 - T, -10 + T, 0), (10, 10 - T, 10)),
        vf.box((-10, -10, 10), (10, 10, 10 + T))]
INNER = (np.array([-10 + T, -10 + T, 0.0]), np.array([10 - T, 10 - T, 10.0]))


def _inside(p):
    return np.all((p > INNER[0]) & (p < INNER[1]), axis=1)


@pytest.fixture(scope="module")
def hall(tmp_path_factory):
    cfg = coarse_cfg()
    ws, _ = make_ws(tmp_path_factory.mktemp("hall"), HALL, cfg, ground_half=30.0)
    return ws, cfg


def test_freespace_reachable_separates_the_sealed_pocket(hall):
    ws, cfg = hall
    vm = read_voxel_map(ws.occupancy)
    fs = FreeSpace(vm, cfg.drone.safety_distance_m, cfg.drone.min_altitude_m,
                   cfg.drone.max_altitude_m)
    src = np.array([[-25.0, -25.0, 3.0], [25.0, -25.0, 3.0]])
    pts = np.array([[0.0, 0.0, 5.0],        # centre of the pocket
                    [-5.0, 4.0, 3.0],       # elsewhere in the pocket
                    [0.0, -18.0, 5.0],      # outside, south of the hall
                    [0.0, 0.0, 20.0]])      # above the roof
    assert fs.point_ok(pts).all()           # all four are safe points...
    assert fs.reachable(src, pts).tolist() == [False, False, True, True]  # ...two are sealed in
    # a source that is itself sealed in reaches nothing outside
    assert not fs.reachable(np.array([[0.0, 0.0, 5.0], src[0]]), pts).any()


@pytest.mark.slow
def test_viewpoints_inside_a_sealed_pocket_are_removed(hall):
    ws, cfg = hall
    res = vp.run(ws, cfg)
    vs = res.viewpoints
    assert len(vs.viewpoints) > 20
    meta = vs.meta
    # the planner did place candidates in the pocket (its inner wall faces are surface)...
    assert meta["unreachable_candidates"] > 0 and meta["unreachable_base_poses"] > 0
    # ...and none of them survive
    assert not _inside(vs.positions).any()
    # every kept pose is reachable from both airports (independent check: Dijkstra paths)
    vm = read_voxel_map(ws.occupancy)
    fs, tops, bad = vp.airport_space(vm, cfg)
    assert len(tops) == 2 and not bad
    for top in tops:
        paths = fs.shortest_paths(top, vs.positions)
        assert all(p is not None for p in paths)
