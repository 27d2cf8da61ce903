"""A drone's way home after exploring: the shortest known-safe way back to its take-off column,
not the whole flown path reversed (which doubled the flight of two drones of four on the
Rotterdam courtyard block)."""

from __future__ import annotations

import numpy as np

from skyplan.geometry.frontier import way_home
from skyplan.geometry.paths import FreeSpace, polyline_length
from tests.routing_scenes import slab_map

SAFETY = 1.0


def _space(*solids) -> FreeSpace:
    return FreeSpace(slab_map(*solids), SAFETY, 1.0, 8.0, stride=2)


# take off at (5, 5, 4), a loop out east and north, ending 12 m north of the top
FLOWN = np.array([[5.0, 5, 4], [40, 5, 4], [40, 30, 4], [20, 30, 4], [5, 30, 4], [5, 17, 4]])
BLOCK = ((16, 16, 0), (70, 50, 14))             # between the outward and the return legs


def _safe(fs: FreeSpace, poly: np.ndarray) -> bool:
    return bool(fs.segments_ok(poly[:-1], poly[1:]).all())


def test_the_way_home_is_the_direct_one_not_the_loop_back():
    fs = _space(BLOCK)
    home = way_home(fs, FLOWN)
    assert np.allclose(home[0], FLOWN[-1]) and np.allclose(home[-1], FLOWN[0])
    assert _safe(fs, home)
    assert polyline_length(home) < 1.05 * np.linalg.norm(FLOWN[-1] - FLOWN[0])
    assert polyline_length(home) < 0.2 * polyline_length(FLOWN)


def test_a_drone_too_close_to_a_new_wall_backs_out_along_its_path_then_cuts_across():
    """A wall seen last, closer to the end point than the safety distance: the roadmap
    cannot start there, so the drone backs out the way it came until the roadmap takes
    over."""
    wall = ((11, 26, 0), (12, 37, 20))             # x 5.5-6 m, y 13-18.5 m, floor to top
    fs = _space(BLOCK, wall)
    assert fs.shortest_path(FLOWN[-1], FLOWN[0]) is None
    home = way_home(fs, FLOWN)
    assert np.allclose(home[0], FLOWN[-1]) and np.allclose(home[-1], FLOWN[0])
    assert np.allclose(home[1], FLOWN[-2])         # backs out the way it came
    assert polyline_length(home) < 0.8 * polyline_length(FLOWN)
    k = next(i for i in range(1, len(home)) if not any(np.allclose(home[i], f) for f in FLOWN))
    assert _safe(fs, home[k - 1:])                 # the part off the flown path is safe


def test_without_any_roadmap_way_the_flown_path_is_retraced():
    fs = _space(BLOCK, ((0, 0, 0), (100, 80, 20)))   # everything occupied now
    assert np.array_equal(way_home(fs, FLOWN), FLOWN[::-1])
    assert np.array_equal(way_home(None, FLOWN), FLOWN[::-1])
    assert way_home(fs, FLOWN[:1]) is None
