"""Merging co-located waypoints never trades a validated segment for an unsafe chord where a
safe choice of the merged waypoint exists (missions/plan.py ``merge_close`` with ``clear``)."""

import numpy as np

from skyplan.missions.model import PlanPoint, Shot
from skyplan.missions.plan import merge_close


def _pt(i, xyz, photo=True):
    return PlanPoint(enu=np.array(xyz, float), lat=0.0, lon=0.0, h=float(xyz[2]),
                     heading_deg=0.0, pitch_deg=0.0, speed_mps=5.0, route_index=i,
                     shots=[Shot(i, 0.0, 0.0)] if photo else [])


def _wall_clear(a, b):
    """A wall on the plane y = 0 for x < 4.2: a chord is clear unless it crosses it there."""
    cross = (a[:, 1] * b[:, 1] < 0)
    t = np.where(cross, a[:, 1] / np.where(cross, a[:, 1] - b[:, 1], 1.0), 0.0)
    x = a[:, 0] + t * (b[:, 0] - a[:, 0])
    return ~(cross & (x < 4.2))


def test_merge_sits_where_the_chord_is_clear():
    # from (0, 1) to two co-located views: the wall (ending at x = 4.2) blocks the first chord
    pts = [_pt(0, [0, 1, 10]), _pt(1, [4.8, -0.2, 10]), _pt(2, [5.2, -0.2, 10])]
    plain = merge_close(pts, 0.6)
    assert len(plain) == 2 and np.allclose(plain[1].enu, [4.8, -0.2, 10])  # first photo point
    assert not _wall_clear(plain[0].enu[None], plain[1].enu[None])[0]
    safe = merge_close(pts, 0.6, _wall_clear)
    assert len(safe) == 2 and np.allclose(safe[1].enu, [5.2, -0.2, 10])
    assert [s.viewpoint_id for s in safe[1].shots] == [1, 2]  # no photo dropped
    assert np.isclose(safe[1].shots[0].offset_m, 0.4)


def test_merge_keeps_first_choice_when_nothing_is_clear():
    pts = [_pt(0, [0, 1, 10]), _pt(1, [1.0, -0.2, 10]), _pt(2, [1.3, -0.2, 10])]
    out = merge_close(pts, 0.6, _wall_clear)
    assert np.allclose(out[1].enu, [1.0, -0.2, 10])  # export's clearance gate then refuses


def test_merge_may_sit_at_a_transit_point_of_the_group():
    # the path bends round the wall's end at (4.5, 0.3): the view (4.5, -0.2) and that bend are
    # 0.5 m apart; from (0, 1) only the bend clears the wall, and from the bend the next point
    pts = [_pt(0, [0, 1, 10]), _pt(1, [4.5, 0.3, 10], photo=False), _pt(2, [4.5, -0.2, 10]),
           _pt(3, [5, -1, 10])]
    assert not _wall_clear(pts[0].enu[None], pts[2].enu[None])[0]
    out = merge_close(pts, 0.6, _wall_clear)
    assert len(out) == 3 and np.allclose(out[1].enu, [4.5, 0.3, 10])
    assert [s.viewpoint_id for s in out[1].shots] == [2] and np.isclose(out[1].shots[0].offset_m,
                                                                        0.5)
    a = np.array([p.enu for p in out[:-1]])
    b = np.array([p.enu for p in out[1:]])
    assert _wall_clear(a, b).all()
