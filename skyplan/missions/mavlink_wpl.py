"""MAVLink "QGC WPL 110" waypoint text file writer and reader.

First line ``QGC WPL 110``; then one line per item with 12 TAB-separated fields: index,
current, frame, command, param1..param4, latitude, longitude, altitude, autocontinue. Line 0 is
the home position (current 1, frame 0, AMSL altitude); the mission items follow from index 1
(the same items as the .plan). Unset params are written as 0 (the text format has no null).
"""

from __future__ import annotations

from pathlib import Path

from skyplan.config.export import ExportConfig
from skyplan.errors import InputError
from skyplan.missions.mavlink_items import (
    FRAME_GLOBAL,
    NAV_WAYPOINT,
    Item,
    build_items,
    home_alt,
    items_to_mission,
)
from skyplan.missions.model import Mission, MissionPlan, parse_name, read_lines

HEADER = "QGC WPL 110"


def _fmt(x: float | None, nd: int) -> str:
    s = f"{0.0 if x is None else float(x):.{nd}f}"
    return "0" if float(s) == 0 else s.rstrip("0").rstrip(".")


def _line(idx: int, current: int, it: Item) -> str:
    p = it.params
    fields = [str(idx), str(current), str(it.frame), str(it.command)]
    fields += [_fmt(v, 6) for v in p[:4]]
    fields += [f"{(p[4] or 0.0):.9f}", f"{(p[5] or 0.0):.9f}", _fmt(p[6], 4), "1"]
    return "\t".join(fields)


def build(plan: MissionPlan, cfg: ExportConfig) -> str:
    home = Item(NAV_WAYPOINT, FRAME_GLOBAL, [0.0, 0.0, 0.0, 0.0, plan.airport_lat,
                                             plan.airport_lon, home_alt(plan)])
    lines = [HEADER, _line(0, 1, home)]
    lines += [_line(i, 0, it) for i, it in enumerate(build_items(plan, cfg), 1)]
    return "\n".join(lines) + "\n"


def write(plan: MissionPlan, cfg: ExportConfig, path: Path) -> None:
    Path(path).write_text(build(plan, cfg))


def read(path: Path) -> list[Mission]:
    """Read a WPL 110 file back (TAB separated, 12 fields, line 0 = home)."""
    path = Path(path)
    lines = read_lines(path, "waypoint file")
    if not lines or lines[0].strip() != HEADER:
        raise InputError(f"first line is not '{HEADER}'", str(path), "is this a WPL file?")
    rows = []
    for n, ln in enumerate(lines[1:], 2):
        f = ln.split("\t")
        if len(f) != 12:
            raise InputError(f"line {n} has {len(f)} TAB-separated fields, not 12", str(path),
                             "re-export the mission")
        try:
            rows.append((int(f[0]), int(f[1]), Item(int(f[3]), int(f[2]),
                                                    [float(v) for v in f[4:11]])))
        except ValueError as err:
            raise InputError(f"line {n}: {err}", str(path), "re-export the mission") from err
    if not rows or rows[0][0] != 0:
        raise InputError("no home line (index 0)", str(path), "re-export the mission")
    if [r[0] for r in rows] != list(range(len(rows))):
        raise InputError("item indices are not 0, 1, 2, ...", str(path), "re-export the mission")
    hp = rows[0][2].params
    return [items_to_mission([r[2] for r in rows[1:]], "mavlink-wpl", str(path),
                             (hp[4], hp[5], hp[6]), parse_name(path.stem))]
