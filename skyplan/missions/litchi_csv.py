"""Litchi mission CSV writer and reader (the 46-column format of Litchi's Mission Hub).

Columns: latitude, longitude, altitude(m), heading(deg), curvesize(m), rotationdir, gimbalmode,
gimbalpitchangle, 15 x (actiontype, actionparam), altitudemode, speed(m/s), poi_latitude,
poi_longitude, poi_altitude(m), poi_altitudemode, photo_timeinterval, photo_distinterval.
Altitudes are relative to the take-off point (altitudemode 0; Litchi has no absolute mode, so
this format is always take-off relative). gimbalmode 2 (interpolate) with the waypoint's pitch;
curvesize 0 (straight segments, stop at each point). Per photo at a waypoint the actions are
rotate aircraft (4) to the heading, tilt camera (5) to the pitch, take photo (1) - up to five
photos (15 actions) where co-located viewpoints were merged; transit waypoints have no action
(-1). Numbers are plain decimals (Litchi rejects scientific notation).
Litchi limits: altitude >= 0, gimbal pitch -90..30, rotate 0..359, 99 waypoints per mission.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skyplan.config.export import ExportConfig
from skyplan.errors import InfeasibleError, InputError
from skyplan.missions.geodesy import TAKEOFF
from skyplan.missions.model import Mission, MissionItem, MissionPlan, parse_name, read_lines

HEADER = ("latitude,longitude,altitude(m),heading(deg),curvesize(m),rotationdir,gimbalmode,"
          "gimbalpitchangle,"
          + ",".join(f"actiontype{i},actionparam{i}" for i in range(1, 16))
          + ",altitudemode,speed(m/s),poi_latitude,poi_longitude,poi_altitude(m),"
            "poi_altitudemode,photo_timeinterval,photo_distinterval")
N_COLUMNS = 46
NO_ACTION, STAY, PHOTO, ROTATE, TILT = -1, 0, 1, 4, 5
PITCH_MIN, PITCH_MAX = -90.0, 30.0


def _plain(x: float, nd: int) -> str:
    """Plain decimal, no exponent, no '-0'."""
    s = f"{float(x):.{nd}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s


def _rotate_param(heading: float) -> float:
    """Heading -> Litchi's rotate-aircraft parameter (0..359; 359.5..360 wraps to 0)."""
    h = round(float(np.mod(heading, 360.0)), 2)
    return 0.0 if h >= 359.5 else min(h, 359.0)


def build(plan: MissionPlan, cfg: ExportConfig) -> str:
    alts = plan.heights(TAKEOFF)
    rows = [HEADER]
    for pt, alt in zip(plan.points, alts, strict=True):
        where = f"drone {plan.drone} sortie {plan.sortie} waypoint {pt.route_index}"
        if alt < 0:
            raise InfeasibleError(f"{where} is {-alt:.2f} m below the take-off point", "litchi-csv",
                                  "Litchi altitudes are >= 0 above take-off; drop litchi-csv "
                                  "from export.formats")
        if not PITCH_MIN <= pt.pitch_deg <= PITCH_MAX:
            raise InfeasibleError(f"{where} has gimbal pitch {pt.pitch_deg:.1f} deg", "litchi-csv",
                                  "Litchi gimbal pitch is -90..30 deg; drop litchi-csv")
        heading = float(np.mod(pt.heading_deg, 360.0))
        actions: list[tuple[int, float]] = []
        for shot in pt.shots:
            if not PITCH_MIN <= shot.pitch_deg <= PITCH_MAX:
                raise InfeasibleError(f"{where} has gimbal pitch {shot.pitch_deg:.1f} deg",
                                      "litchi-csv", "Litchi gimbal pitch is -90..30 deg; drop "
                                      "litchi-csv")
            actions += [(ROTATE, _rotate_param(shot.heading_deg)), (TILT, shot.pitch_deg),
                        (PHOTO, 0)]
        if len(actions) > 15:
            raise InfeasibleError(f"{where} needs {len(actions)} actions", "litchi-csv",
                                  "Litchi allows 15 actions per waypoint; drop litchi-csv")
        actions += [(NO_ACTION, 0)] * (15 - len(actions))
        cols = [_plain(pt.lat, 8), _plain(pt.lon, 8), _plain(alt, 3), _plain(heading, 2),
                "0", "0", "2", _plain(pt.pitch_deg, 2)]
        for t, p in actions:
            cols += [str(t), _plain(p, 2) if t in (ROTATE, TILT) else "0"]
        cols += ["0", _plain(pt.speed_mps, 2), "0", "0", "0", "0", "-1", "-1"]
        rows.append(",".join(cols))
    return "\n".join(rows) + "\n"


def write(plan: MissionPlan, cfg: ExportConfig, path: Path) -> None:
    Path(path).write_text(build(plan, cfg))


def read(path: Path) -> list[Mission]:
    """Read a Litchi CSV back (altitudes relative to take-off)."""
    path = Path(path)
    lines = read_lines(path, "CSV")
    if not lines or not lines[0].startswith("latitude,longitude,altitude(m)"):
        raise InputError("no Litchi header line", str(path), "is this a Litchi CSV?")
    items = []
    for n, ln in enumerate(lines[1:], 2):
        c = ln.split(",")
        if len(c) != N_COLUMNS:
            raise InputError(f"line {n} has {len(c)} columns, not {N_COLUMNS}", str(path),
                             "re-export the mission")
        try:
            v = [float(x) for x in c]
        except ValueError as err:
            raise InputError(f"line {n}: {err}", str(path), "re-export the mission") from err
        if int(v[38]) != 0:
            raise InputError(f"line {n}: altitudemode {int(v[38])} (above ground) is not "
                             "supported", str(path), "use altitudes relative to take-off")
        acts = [(int(v[8 + 2 * k]), v[9 + 2 * k]) for k in range(15)]
        item = MissionItem("waypoint", v[0], v[1], v[2], heading_deg=v[3],
                           gimbal_pitch_deg=v[7] if int(v[6]) == 2 else None,
                           speed_mps=v[39] if v[39] > 0 else None)
        heading, pitch = item.heading_deg, item.gimbal_pitch_deg
        for t, p in acts:
            if t == ROTATE:
                item.heading_deg = p
            elif t == TILT:
                item.gimbal_pitch_deg = p
            elif t == PHOTO:
                item.add_shot()
        if item.shots:  # the waypoint's heading column is its first photo's (exact there)
            item.shots[0].heading_deg = heading
            item.heading_deg, item.gimbal_pitch_deg = heading, item.shots[0].pitch_deg
        else:
            item.heading_deg, item.gimbal_pitch_deg = heading, pitch
        items.append(item)
    names = parse_name(path.stem)
    return [Mission(format="litchi-csv", drone=names.get("drone"), sortie=names.get("sortie"),
                    n_sorties=names.get("n_sorties"), height_ref=TAKEOFF, items=items)]
