"""QGroundControl ``.plan`` (JSON) writer and reader.

Top level: fileType "Plan", version 1, groundStation, mission {version 2, firmwareType (12 PX4,
3 ArduPilot), vehicleType 2 (quadrotor), cruiseSpeed, hoverSpeed, globalPlanAltitudeMode (1
relative, 2 absolute), plannedHomePosition [lat, lon, AMSL alt], items}, geoFence (one
inclusion polygon: the site bounds, ``export.geofence_margin_m`` around every waypoint and
airport; version 2) and rallyPoints (every drone's airport at the return-home height above
take-off, version 2). Each item is a SimpleItem with exactly 7 params (null where
unset: JSON has no NaN), a numeric frame and command, boolean autoContinue and doJumpId (its
1-based sequence number, as QGroundControl writes it).
"""

from __future__ import annotations

import json
from pathlib import Path

from skyplan.config.export import ExportConfig
from skyplan.errors import InputError
from skyplan.missions.mavlink_items import Item, build_items, home_alt, items_to_mission
from skyplan.missions.model import Mission, MissionPlan, parse_name

FIRMWARE = {"px4": 12, "ardupilot": 3}
VEHICLE_QUADROTOR = 2


def _p(x: float | None) -> float | None:
    return None if x is None else round(float(x), 9)


def build(plan: MissionPlan, cfg: ExportConfig) -> dict:
    """The .plan document of one plan."""
    items = [{"type": "SimpleItem", "command": it.command, "frame": it.frame,
              "params": [_p(x) for x in it.params], "autoContinue": True, "doJumpId": seq}
             for seq, it in enumerate(build_items(plan, cfg), 1)]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "skyplan",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE[cfg.mavlink_firmware],
            "vehicleType": VEHICLE_QUADROTOR,
            "cruiseSpeed": round(plan.speed_mps, 3),
            "hoverSpeed": round(plan.speed_mps, 3),
            "globalPlanAltitudeMode": 1 if cfg.height_mode == "relative" else 2,
            "plannedHomePosition": [round(plan.airport_lat, 9), round(plan.airport_lon, 9),
                                    round(home_alt(plan), 3)],
            "items": items,
        },
        "geoFence": {"circles": [], "polygons": [{
            "inclusion": True, "version": 1,
            "polygon": [[round(a, 9), round(b, 9)] for a, b in plan.fence]}]
            if plan.fence else [], "version": 2},
        "rallyPoints": {"points": [[round(a, 9), round(b, 9), round(plan.rth_height_rel, 2)]
                                   for a, b in plan.rally], "version": 2},
    }


def write(plan: MissionPlan, cfg: ExportConfig, path: Path) -> None:
    Path(path).write_text(json.dumps(build(plan, cfg), allow_nan=False) + "\n")


def read(path: Path) -> list[Mission]:
    """Read a .plan back (simple items only; complex items are refused)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        if data.get("fileType") != "Plan":
            raise ValueError("fileType is not 'Plan'")
        mission = data["mission"]
        home = tuple(float(v) for v in mission["plannedHomePosition"])
        items = []
        for raw in mission["items"]:
            if raw.get("type") != "SimpleItem":
                raise ValueError(f"unsupported item type {raw.get('type')!r}")
            params = [None if v is None else float(v) for v in raw["params"]]
            items.append(Item(int(raw["command"]), int(raw["frame"]), params))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise InputError(f"malformed QGroundControl plan ({err})", str(path),
                         "re-export the mission") from err
    m = items_to_mission(items, "qgc-plan", str(path), home, parse_name(path.stem))
    m.meta["firmwareType"] = mission.get("firmwareType")
    fence = data.get("geoFence", {}).get("polygons") or []
    m.meta["fence"] = [[tuple(p) for p in f.get("polygon", [])] for f in fence]
    m.meta["rally"] = [tuple(p) for p in data.get("rallyPoints", {}).get("points", [])]
    return [m]
