"""MAVLink mission items shared by the QGroundControl .plan and the "QGC WPL 110" writers.

Item sequence of one file: NAV_TAKEOFF at the airport, DO_CHANGE_SPEED, then per waypoint
NAV_WAYPOINT (param4 yaw = heading, param1 hold = capture time at viewpoints); a waypoint with
several photos (co-located viewpoints merged) repeats NAV_WAYPOINT at the same position once
per further photo, with that photo's yaw. A photo's waypoint is preceded by
DO_GIMBAL_MANAGER_PITCHYAW (pitch, yaw 0 relative to the vehicle, flags 12 = roll and pitch
lock) - and for ArduPilot, which ignores NAV_WAYPOINT's yaw, CONDITION_YAW (absolute
heading) - so the camera is aimed on the way in and settles during the hold, and followed by
IMAGE_START_CAPTURE (one image, sequence number from 1). At the end: NAV_LAND at the airport
(when the last waypoint is right above it) or NAV_RETURN_TO_LAUNCH.
Navigation items use frame 3 (global, relative altitude) or 0 (global, AMSL) in absolute mode;
DO_ and CONDITION_ items use frame 2 (mission). Unset params are None (null in .plan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyplan.config.export import ExportConfig
from skyplan.errors import InputError
from skyplan.missions.geodesy import AMSL, ORIGIN, TAKEOFF
from skyplan.missions.model import Mission, MissionItem, MissionPlan

NAV_WAYPOINT = 16
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
CONDITION_YAW = 115
DO_CHANGE_SPEED = 178
DO_DIGICAM_CONTROL = 203
DO_MOUNT_CONTROL = 205
DO_GIMBAL_MANAGER_PITCHYAW = 1000
IMAGE_START_CAPTURE = 2000

FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
NAV_COMMANDS = {NAV_WAYPOINT, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF}
GIMBAL_FLAGS = 12  # GIMBAL_MANAGER_FLAGS_ROLL_LOCK | PITCH_LOCK: yaw follows the vehicle
GIMBAL_YAW_LOCK = 16


@dataclass
class Item:
    command: int
    frame: int
    params: list[float | None]  # exactly 7

    def __post_init__(self) -> None:
        if len(self.params) != 7:
            raise ValueError("a MAVLink mission item has exactly 7 params")


def home_alt(plan: MissionPlan) -> float:
    """Planned home altitude (AMSL when known, else the origin-reference height)."""
    if plan.frame.knows(AMSL):
        return plan.airport_height(AMSL)
    return plan.airport_height(ORIGIN) + plan.frame.h0


def build_items(plan: MissionPlan, cfg: ExportConfig) -> list[Item]:
    """The mission items of one plan (home not included)."""
    if cfg.height_mode == "relative":
        frame, alts, base = FRAME_GLOBAL_RELATIVE_ALT, plan.heights(TAKEOFF), 0.0
    else:
        frame = FRAME_GLOBAL
        alts = plan.heights(AMSL, "MAVLink absolute altitudes")
        base = plan.airport_height(AMSL, "MAVLink absolute altitudes")
    items: list[Item] = [Item(NAV_TAKEOFF, frame, [0.0, None, None, None, plan.airport_lat,
                                                   plan.airport_lon,
                                                   base + plan.takeoff_alt_rel()])]
    items.append(Item(DO_CHANGE_SPEED, FRAME_MISSION, [1.0, plan.speed_mps, -1.0, 0.0, 0.0,
                                                       0.0, 0.0]))
    shot = 0
    for pt, alt in zip(plan.points, alts, strict=True):
        if not pt.shots:
            items.append(Item(NAV_WAYPOINT, frame, [0.0, 0.0, 0.0, round(pt.heading_deg, 4),
                                                    pt.lat, pt.lon, float(alt)]))
        for s in pt.shots:  # aim on the way in, so the hold at the waypoint lets it settle
            if cfg.mavlink_firmware == "ardupilot":
                items.append(Item(CONDITION_YAW, FRAME_MISSION,
                                  [round(s.heading_deg, 4), plan.yaw_rate_dps, 0.0, 0.0, 0.0,
                                   0.0, 0.0]))
            items.append(Item(DO_GIMBAL_MANAGER_PITCHYAW, FRAME_MISSION,
                              [round(s.pitch_deg, 4), 0.0, None, None, float(GIMBAL_FLAGS),
                               0.0, 0.0]))
            items.append(Item(NAV_WAYPOINT, frame, [plan.capture_s, 0.0, 0.0,
                                                    round(s.heading_deg, 4), pt.lat, pt.lon,
                                                    float(alt)]))
            shot += 1
            items.append(Item(IMAGE_START_CAPTURE, FRAME_MISSION,
                              [0.0, 0.0, 1.0, float(shot), 0.0, 0.0, 0.0]))
    if plan.finish == "land":
        items.append(Item(NAV_LAND, frame, [0.0, 0.0, None, None, plan.airport_lat,
                                            plan.airport_lon, base]))
    elif plan.finish == "rth":
        items.append(Item(NAV_RETURN_TO_LAUNCH, FRAME_MISSION, [0.0] * 7))
    return items


def _v(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def items_to_mission(items: list[Item], fmt: str, where: str, home: tuple | None,
                     names: dict) -> Mission:
    """Interpret MAVLink items (as a flight controller would) into a Mission."""
    nav_frames = {it.frame for it in items if it.command in NAV_COMMANDS
                  and it.command != NAV_RETURN_TO_LAUNCH}
    if len(nav_frames) > 1:
        raise InputError(f"mixed altitude frames {sorted(nav_frames)}", where,
                         "skyplan reads missions in one frame (3 relative or 0 AMSL)")
    frame = nav_frames.pop() if nav_frames else FRAME_GLOBAL_RELATIVE_ALT
    if frame not in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT):
        raise InputError(f"unsupported frame {frame}", where, "use frame 0 or 3")
    ref = TAKEOFF if frame == FRAME_GLOBAL_RELATIVE_ALT else AMSL
    out: list[MissionItem] = []
    speed = None
    finish = "hover"
    last: MissionItem | None = None
    yaw = None                      # pending CONDITION_YAW heading
    gimbal: tuple | None = None     # gimbal state: (pitch, yaw, yaw is absolute)

    def aim(item: MissionItem) -> None:
        if gimbal is None:
            return
        item.gimbal_pitch_deg = gimbal[0]
        if gimbal[1] is not None:
            base = 0.0 if gimbal[2] else (item.heading_deg or 0.0)
            item.gimbal_yaw_deg = float(np.mod(base + gimbal[1], 360.0))

    for it in items:
        p = it.params
        if it.command == NAV_TAKEOFF:
            out.append(MissionItem("takeoff", p[4], p[5], p[6]))
            last = None
        elif it.command == NAV_WAYPOINT:
            last = MissionItem("waypoint", p[4], p[5], p[6], speed_mps=speed,
                               heading_deg=_v(p[3]) if _v(p[3]) is not None else yaw)
            aim(last)
            out.append(last)
        elif it.command == NAV_LAND:
            out.append(MissionItem("land", p[4], p[5], p[6]))
            finish, last = "land", None
        elif it.command == NAV_RETURN_TO_LAUNCH:
            out.append(MissionItem("rth", np.nan, np.nan, np.nan))
            finish, last = "rth", None
        elif it.command == DO_CHANGE_SPEED and _v(p[1]) and p[1] > 0:
            speed = float(p[1])
        elif it.command == CONDITION_YAW and _v(p[0]) is not None and not p[3]:
            yaw = float(p[0])
        elif it.command in (DO_GIMBAL_MANAGER_PITCHYAW, DO_MOUNT_CONTROL):
            if it.command == DO_MOUNT_CONTROL:  # legacy: p1 pitch, p3 yaw (vehicle frame)
                gimbal = (_v(p[0]), _v(p[2]), False)
            else:
                gimbal = (_v(p[0]), _v(p[1]), bool(int(p[4] or 0) & GIMBAL_YAW_LOCK))
            if last is not None and not last.photo:  # QGC style: gimbal item after the waypoint
                aim(last)
        elif last is not None and (it.command == IMAGE_START_CAPTURE or (
                it.command == DO_DIGICAM_CONTROL and (p[4] or 0) == 1)):
            aim(last)
            last.add_shot()
    for m in out:
        if m.heading_deg is not None:
            m.heading_deg = float(np.mod(m.heading_deg, 360.0))
    return Mission(format=fmt, drone=names.get("drone"), sortie=names.get("sortie"),
                   n_sorties=names.get("n_sorties"), height_ref=ref, home=home, items=out,
                   finish=finish)
