"""`skyplan validate` catches a planted violation in each category."""

from __future__ import annotations

import copy
import hashlib
import json

import numpy as np
import pytest

from skyplan.formats.routes import routes_from_dict, routes_to_dict, write_routes
from skyplan.geometry.flight import resolve_fleet
from skyplan.geometry.safety import check_routes
from skyplan.steps.route import DroneTask, plan_routes
from tests.routing_scenes import box_map, config
from tests.test_route import _asg, _workspace
from tests.util import run_cli

FLEET = [{"id": "A", "airport": (-10.0, -15.0, 0.0)}]
WALL = ((-0.5, -10.0, 0.0), (0.5, 10.0, 12.0))


@pytest.fixture(scope="module")
def planned():
    vm = box_map(boxes=[WALL])
    cfg = config(fleet=FLEET)
    spec = resolve_fleet(cfg)[0]
    pts = np.array([[-4.0, 0, 5], [4.0, 0, 5], [-4, 4, 5], [4, 4, 5]])
    task = DroneTask(spec=spec, points=pts, yaw=np.array([0.0, 90, 180, 270]),
                     pitch=np.array([0.0, -30, -10, 0]), ids=[0, 1, 2, 3])
    routes = plan_routes([task], vm, cfg)
    return vm, cfg, routes_to_dict(routes)


def _kinds(vm, cfg, data, ids=(0, 1, 2, 3)):
    return {v["kind"] for v in check_routes(routes_from_dict(data), vm, cfg, list(ids))}


def test_clean_plan_passes(planned):
    vm, cfg, data = planned
    assert check_routes(routes_from_dict(data), vm, cfg, [0, 1, 2, 3]) == []


def test_each_planted_violation_is_caught(planned):
    vm, cfg, data = planned
    wps = data["drones"][0]["sorties"][0]["waypoints"]
    transit = [i for i, w in enumerate(wps) if w["viewpoint_id"] is None and 1 < i < len(wps) - 2]
    vp = [i for i, w in enumerate(wps) if w["viewpoint_id"] is not None]
    assert transit and vp

    def planted(fn):
        d = copy.deepcopy(data)
        fn(d["drones"][0]["sorties"][0]["waypoints"], d["drones"][0]["sorties"][0])
        return d

    # clearance: a transit point pulled onto the wall (a segment through it, ends still safe)
    def through_wall(w, s):
        w[transit[0]]["position"] = [0.0, 0.0, 5.0]
    assert "clearance" in _kinds(vm, cfg, planted(through_wall))

    # clearance on a segment whose ends are both safe: an extra point on the far side of the wall
    def crossing(w, s):
        p = w[vp[0]]["position"]
        w.insert(vp[0] + 1, {"position": [-p[0], p[1], p[2]], "viewpoint_id": None,
                             "yaw_deg": w[vp[0]]["yaw_deg"], "pitch_deg": w[vp[0]]["pitch_deg"]})
        w.insert(vp[0] + 2, dict(w[vp[0]], viewpoint_id=None))
    kinds = [v for v in check_routes(routes_from_dict(planted(crossing)), vm, cfg, [0, 1, 2, 3])
             if v["kind"] == "clearance"]
    assert kinds and all("segment" in v for v in kinds)

    # altitude: the same plan against a lower ceiling
    low = config(fleet=FLEET, drone={"max_altitude_m": 4.0})
    assert "altitude" in _kinds(vm, low, data)

    # battery: a smaller battery, and a declared duration that is not what the waypoints take
    small = config(fleet=FLEET, drone={"endurance_s": 60.0, "reserve_frac": 0.1})
    assert "battery" in _kinds(vm, small, data)

    def lie(w, s):
        s["duration_s"] = s["duration_s"] * 0.5
    assert "battery" in _kinds(vm, cfg, planted(lie))

    # coverage: a viewpoint visited twice, and one never visited
    def twice(w, s):
        w[transit[0]]["viewpoint_id"] = w[vp[0]]["viewpoint_id"]
    assert "coverage" in _kinds(vm, cfg, planted(twice))
    assert "coverage" in _kinds(vm, cfg, data, ids=(0, 1, 2, 3, 4))

    # NaN
    def nan(w, s):
        w[vp[1]]["yaw_deg"] = float("nan")
    assert "nan" in _kinds(vm, cfg, planted(nan))

    # endpoint: a sortie that does not come back to the airport
    def open_end(w, s):
        del w[-1]
    assert "endpoint" in _kinds(vm, cfg, planted(open_end))

    # take-off column blocked near the ground: an obstacle right next to the airport
    vm2 = box_map(boxes=[WALL, ((-9.5, -15.5, 0.0), (-9.0, -14.5, 1.5))])
    assert "clearance" in _kinds(vm2, cfg, data)

    # gimbal limits
    def tilt(w, s):
        w[vp[0]]["pitch_deg"] = 80.0
    assert "gimbal" in _kinds(vm, cfg, planted(tilt))


def test_validate_cli(planned, tmp_path):
    vm, cfg, data = planned
    from tests.routing_scenes import viewpoint_set

    vs = viewpoint_set([[-4.0, 0, 5], [4.0, 0, 5], [-4, 4, 5], [4, 4, 5]])
    ws = _workspace(tmp_path, vm, vs, cfg, _asg({"A": [0, 1, 2, 3]}))
    write_routes(ws.routes, routes_from_dict(data))
    r = run_cli("validate", ws.root)
    assert r.returncode == 0, r.stderr
    rep = json.loads(ws.validation.read_text())
    assert rep["ok"] is True and rep["checked"]["viewpoints"] == 4
    bad = copy.deepcopy(data)
    bad["drones"][0]["sorties"][0]["waypoints"][3]["position"][2] = 200.0
    ws.routes.write_text(json.dumps(bad))
    r = run_cli("validate", ws.root)
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    rep = json.loads(ws.validation.read_text())
    assert rep["ok"] is False and rep["violations"]
    assert rep["routes_sha256"] == hashlib.sha256(ws.routes.read_bytes()).hexdigest()
    v = rep["violations"][0]
    assert set(v) >= {"kind", "drone", "sortie", "detail"} and ("waypoint" in v or "segment" in v)
