"""`routing.allocation: eq10`: the paper's eq. 10 as written, against the default allocation."""

from __future__ import annotations

import numpy as np

from skyplan.steps.assign import allocate
from tests.routing_scenes import config
from tests.test_assign import _inp, _ring


def test_eq10_as_written_is_cheapest_drone_per_viewpoint_and_default_beats_its_makespan():
    pts = _ring(160)
    fleet = [{"id": "A", "airport": (-20.0, 0.0, 0.0)},
             {"id": "B", "airport": (26.0, 0.0, 0.0), "endurance_s": 2000.0}]
    cfg = config(fleet=fleet)
    inp = _inp(pts, cfg)
    al = allocate(inp, cfg, method="eq10")
    air = np.array([f["airport"] for f in fleet])
    e = np.array([3000.0, 2000.0])
    cost = np.linalg.norm(pts[None] - air[:, None], axis=2) + ((3000.0 - e) * 2.4)[:, None]
    assert np.array_equal(al.labels, cost.argmin(axis=0))
    assert al.method == "eq10-as-written"
    # B's endurance term (1000 s x 2.4 = 2400 m) outweighs any distance: A gets everything
    assert (al.labels == 0).all()
    default = allocate(inp, cfg)
    assert default.times_s.max() < 0.75 * al.times_s.max()
