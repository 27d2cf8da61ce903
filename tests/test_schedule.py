"""Three-stage pipeline timeline: eq. 11, a hand-solved optimum, the schedule step."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skyplan import timeline
from skyplan.steps import blocks as blocks_step
from skyplan.steps import schedule as schedule_step
from tests.site_fixtures import district_scene, make_site


@pytest.mark.parametrize("b", [1, 2, 5, 12])
def test_equal_stage_times_reproduce_eq11(b):
    t = np.full((b, 3), 18.0 * 60)
    assert timeline.makespan(t) == timeline.eq11(t) == (b + 3 - 1) * 18.0 * 60


def test_simulated_never_exceeds_eq11_and_respects_order():
    rng = np.random.default_rng(1)
    t = rng.uniform(5, 50, (7, 3))
    start, end = timeline.simulate(t)
    assert timeline.makespan(t) <= timeline.eq11(t)
    assert np.all(start[:, 1:] >= end[:, :-1] - 1e-9)  # a block's stages in order
    assert np.all(start[1:] >= end[:-1] - 1e-9)  # one block at a time per stage
    assert np.allclose(end - start, t)


def test_known_optimum_small_case():
    # 3 identical blocks: explore 10, reconstruct 12, capture work 60 shared by N drones.
    # Identical jobs in a flow shop: T = t1 + t2 + t3 + (B - 1) * max(t1, t2, t3).
    b, t1, t3, work = 3, 10.0, 12.0, 60.0
    cur = timeline.curve(np.full(b, t1), lambda n: np.full(b, work / n), np.full(b, t3), 8)
    hand = [t1 + work / n + t3 + (b - 1) * max(t1, work / n, t3) for n in range(1, 9)]
    assert [c[1] for c in cur] == pytest.approx(hand)
    assert hand[:6] == pytest.approx([202, 112, 82, 67, 58, 56])
    # N = 5 -> 8 still gains 7.8 % > 5 %; from N = 6 at most 4.5 %: N = 6
    assert timeline.choose_n([c[1] for c in cur], 0.05) == 6
    assert timeline.choose_n([c[1] for c in cur], 0.0) == 8
    assert timeline.choose_n([c[1] for c in cur], 0.5) == 3  # 112 -> 53.5 is 52 %


def test_schedule_step_from_estimates(tmp_path):
    ws = make_site(tmp_path / "site", district_scene(2, 1),
                   {"planning": {"gsd_m": 0.015}, "drone": {"endurance_s": 1500.0}})
    blocks_step.run(ws)
    res = schedule_step.run(ws)
    data = json.loads(ws.schedule.read_text())
    assert data["n_blocks"] >= 2 and data["capture_drones"] == res.n
    totals = [c["t_total_s"] for c in data["curve"]]
    assert len(totals) == 8
    assert all(a >= b - 1e-6 for a, b in zip(totals[:-1], totals[1:], strict=True))
    n = data["capture_drones"]
    assert all(totals[n - 1] - t <= 0.05 * totals[n - 1] + 1e-6 for t in totals[n:])
    assert data["t_total_s"] <= data["t_eq11_s"] + 1e-6
    last = data["blocks"][-1]["stages"]["reconstruct"]["end_s"]
    assert last == pytest.approx(data["t_total_s"])
    assert all(b["source"]["explore"] == "estimate" for b in data["blocks"])
    assert ws.schedule_gantt.stat().st_size > 1000 and ws.schedule_curve.stat().st_size > 1000
    files = [ws.schedule, ws.schedule_gantt, ws.schedule_curve]
    before = [p.read_bytes() for p in files]
    schedule_step.run(ws)
    assert [p.read_bytes() for p in files] == before
    forced = schedule_step.run(ws, n=1)
    assert forced.n == 1 and forced.t_total_s == pytest.approx(totals[0], abs=0.01)
