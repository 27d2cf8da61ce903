"""``WS/assignment.json`` and ``WS/routes.json``.

assignment.json: ``format`` "skyplan-assignment", ``method``, ``drones``: list of {``id``,
``viewpoint_ids``, ``mass_s`` (work per viewpoint, s), ``expected_time_s``, ``cost``
{``distance_m``, ``endurance_term``, ``total``}}, ``meta``.

routes.json: ``format`` "skyplan-routes", ``drones``: list of {``id``, ``airport`` [x,y,z],
``sorties``: list of {``waypoints``: list of {``position`` [x,y,z], ``viewpoint_id`` (int, or
null for transit points around obstacles), ``yaw_deg``, ``pitch_deg``}, ``length_m``,
``duration_s``}, ``length_m``, ``duration_s``, ``battery_swap_s``, ``initial_swap``,
``total_time_s``}, ``makespan_s``, ``meta``.
Each sortie starts and ends at the drone's airport (a battery swap between sorties).
``duration_s`` of a drone is the sum of its sorties' flight times; ``total_time_s`` adds the
battery swaps (between sorties, and before the first when ``initial_swap``); ``makespan_s`` is
the largest ``total_time_s``. Files without the swap keys read as no swap time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skyplan.fileio import read_json, write_json
from skyplan.formats.fields import parsing, vec


@dataclass
class DroneAssignment:
    id: str
    viewpoint_ids: list[int]
    mass_s: list[float]
    expected_time_s: float
    cost: dict[str, float] = field(default_factory=dict)


@dataclass
class Assignment:
    drones: list[DroneAssignment]
    method: str
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class Waypoint:
    position: tuple[float, float, float]
    viewpoint_id: int | None
    yaw_deg: float
    pitch_deg: float


@dataclass
class Sortie:
    waypoints: list[Waypoint]
    length_m: float
    duration_s: float


@dataclass
class DroneRoute:
    id: str
    airport: tuple[float, float, float]
    sorties: list[Sortie]
    battery_swap_s: float = 0.0
    initial_swap: bool = False

    @property
    def length_m(self) -> float:
        return sum(s.length_m for s in self.sorties)

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.sorties)

    @property
    def total_time_s(self) -> float:
        swaps = max(0, len(self.sorties) - 1) + (1 if self.initial_swap and self.sorties else 0)
        return self.duration_s + swaps * self.battery_swap_s


@dataclass
class Routes:
    drones: list[DroneRoute]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def makespan_s(self) -> float:
        return max((d.total_time_s for d in self.drones), default=0.0)


def _r(x: float, nd: int = 4) -> float:
    if not math.isfinite(x):
        raise ValueError("non-finite value in plan")
    return round(float(x), nd)


def write_assignment(path: str | Path, a: Assignment) -> None:
    write_json(path, {
        "format": "skyplan-assignment", "version": 1, "method": a.method,
        "drones": [{"id": d.id, "viewpoint_ids": [int(i) for i in d.viewpoint_ids],
                    "mass_s": [_r(m, 3) for m in d.mass_s],
                    "expected_time_s": _r(d.expected_time_s, 2),
                    "cost": {k: _r(v, 4) for k, v in d.cost.items()}} for d in a.drones],
        "meta": a.meta,
    })


def read_assignment(path: str | Path) -> Assignment:
    data = read_json(path, "assignment file")
    with parsing("assignment", str(path), "rerun `skyplan assign`"):
        drones = [DroneAssignment(id=str(d["id"]), viewpoint_ids=[int(i) for i in
                                                                   d["viewpoint_ids"]],
                                  mass_s=[float(m) for m in d["mass_s"]],
                                  expected_time_s=float(d["expected_time_s"]),
                                  cost={k: float(v) for k, v in d.get("cost", {}).items()})
                  for d in data["drones"]]
        return Assignment(drones=drones, method=str(data["method"]),
                          meta=dict(data.get("meta", {})))


def routes_to_dict(r: Routes) -> dict[str, Any]:
    return {
        "format": "skyplan-routes", "version": 1,
        "drones": [{
            "id": d.id, "airport": [_r(x) for x in d.airport],
            "sorties": [{
                "waypoints": [{"position": [_r(x) for x in w.position],
                               "viewpoint_id": None if w.viewpoint_id is None
                               else int(w.viewpoint_id),
                               "yaw_deg": _r(w.yaw_deg, 3), "pitch_deg": _r(w.pitch_deg, 3)}
                              for w in s.waypoints],
                "length_m": _r(s.length_m, 3), "duration_s": _r(s.duration_s, 2)}
                for s in d.sorties],
            "length_m": _r(d.length_m, 3), "duration_s": _r(d.duration_s, 2),
            "battery_swap_s": _r(d.battery_swap_s, 2), "initial_swap": bool(d.initial_swap),
            "total_time_s": _r(d.total_time_s, 2)}
            for d in r.drones],
        "makespan_s": _r(r.makespan_s, 2),
        "meta": r.meta,
    }


def routes_from_dict(data: dict[str, Any], where: str = "routes.json") -> Routes:
    with parsing("routes file", where, "rerun `skyplan route`"):
        drones = []
        for d in data["drones"]:
            sorties = []
            for s in d["sorties"]:
                wps = [Waypoint(position=vec(w["position"], 3, "waypoint position"),
                                viewpoint_id=None if w["viewpoint_id"] is None
                                else int(w["viewpoint_id"]),
                                yaw_deg=float(w["yaw_deg"]), pitch_deg=float(w["pitch_deg"]))
                       for w in s["waypoints"]]
                sorties.append(Sortie(waypoints=wps, length_m=float(s["length_m"]),
                                      duration_s=float(s["duration_s"])))
            drones.append(DroneRoute(id=str(d["id"]), airport=vec(d["airport"], 3, "airport"),
                                     sorties=sorties,
                                     battery_swap_s=float(d.get("battery_swap_s", 0.0)),
                                     initial_swap=bool(d.get("initial_swap", False))))
        return Routes(drones=drones, meta=dict(data.get("meta", {})))


def write_routes(path: str | Path, r: Routes) -> None:
    write_json(path, routes_to_dict(r))


def read_routes(path: str | Path) -> Routes:
    return routes_from_dict(read_json(path, "routes file"), str(path))
