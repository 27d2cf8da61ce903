"""The pilot's flight card (``missions/flight-card.md`` and ``.html``) of one mission export.

What to fly, in which order, from where, and what to set in each app that the mission files
cannot carry. Built from the same plans the files are written from, so every number on the
card is the files' own; the Markdown and the HTML are two renderings of one list of blocks.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.formats.routes import Routes
from skyplan.missions.geodesy import AMSL, ELLIPSOID
from skyplan.missions.model import MissionPlan
from skyplan.missions.plan import format_limits

APPS = {"dji-wpml": "DJI Pilot 2 / FlightHub 2 (.kmz)", "litchi-csv": "Litchi (.csv)",
        "qgc-plan": "QGroundControl (.plan)",
        "mavlink-wpl": "Mission Planner / MAVLink (.waypoints)",
        "kml": "Google Earth preview (.kml)", "geojson": "GIS preview (.geojson)"}


@dataclass
class Block:
    kind: str                 # "h1", "h2", "p", "ul", "table"
    text: str = ""
    rows: list[list[str]] | None = None  # table rows (first = header) or list items ([s])


def _clock(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60}:{s % 60:02d}"


def _settings(fmt: str, cfg: SkyplanConfig, rth: float, finish: set[str]) -> list[str]:
    e = cfg.export
    lim = format_limits(cfg, fmt)
    litchi_end = {"land": "Land", "rth": "RTH"}.get(next(iter(finish)), "") if len(finish) == 1 \
        else "per sortie: Land where it ends above take-off, else RTH"
    end = " / ".join(sorted({"land": "land in place above the take-off point",
                             "rth": "return to home"}[f] for f in finish))
    if fmt == "dji-wpml":
        return [f"Import the KMZ in {lim.app} (route library); check that the aircraft and "
                f"payload it shows are this rig (droneEnumValue {e.dji_drone_enum}, "
                f"payloadEnumValue {e.dji_payload_enum}).",
                f"Set the return-to-home altitude to at least {rth:.0f} m (the file carries "
                f"{rth:.1f} m as globalRTHHeight; the app setting wins).",
                f"Finish action (in the file): {end}; RC signal lost: {e.rc_lost_action}.",
                "Take off from the marked take-off point: heights are "
                + ("relative to it." if e.height_mode == "relative" else "WGS84 ellipsoidal.")]
    if fmt == "litchi-csv":
        return ["Mission Hub: import the CSV (Missions > Import), one mission per battery.",
                "Heading Mode: Custom (the waypoint headings are the camera directions).",
                "Path Mode: Straight Lines; default curve size 0.",
                f"Finish Action: {litchi_end}; RTH altitude in Litchi settings at least "
                f"{rth:.0f} m.",
                f"Cruising speed and max speed: {_speed(cfg):g} m/s; gimbal pitch mode: "
                "Interpolate; leave 'Above Ground' off (altitudes are above take-off).",
                f"Limits held: {lim.min_waypoints}-{lim.max_waypoints} waypoints, "
                f">= {lim.min_spacing_m:g} m apart, <= {lim.max_actions} actions per waypoint."]
    if fmt in ("qgc-plan", "mavlink-wpl"):
        fw = e.mavlink_firmware
        rtl = (f"RTL_RETURN_ALT >= {rth:.0f} (m)" if fw == "px4"
               else f"RTL_ALT >= {rth * 100:.0f} (cm)")
        return [f"Open the file in {lim.app}; firmware {fw}; upload before take-off.",
                f"Parameters the file cannot set: {rtl}.",
                "The camera must answer MAVLink IMAGE_START_CAPTURE and the gimbal "
                "DO_GIMBAL_MANAGER_PITCHYAW (gimbal manager protocol).",
                f"Hold {cfg.drone.capture_s:g} s at each photo waypoint is in the file; "
                f"sorties end: {end}."]
    return ["Preview only: open it to check the routes on a map; not for flying."]


def _speed(cfg: SkyplanConfig) -> float:
    return float(cfg.export.speed_mps or cfg.drone.speed_mps)


def card_blocks(plans: dict[str, list[MissionPlan]], routes: Routes, cfg: SkyplanConfig,
                files: dict[tuple[str, str], str], title: str, heights: str = "") -> list[Block]:
    """The card's blocks. ``files`` maps (format, plan name) to the file's path in the export."""
    fmts = list(plans)
    any_plans = next(iter(plans.values()))
    frame = any_plans[0].frame
    rth = max(p.rth_height_rel for p in any_plans)
    g = cfg.geo
    heights = ("relative to each drone's take-off point" if cfg.export.height_mode == "relative"
               else "absolute (DJI: WGS84 ellipsoid; MAVLink and KML: AMSL)")
    out = [Block("h1", f"Flight card: {title}"),
           Block("p", f"Site origin {g.lat_deg:.7f}, {g.lon_deg:.7f}, height {g.height_m:g} m "
                      f"({g.height_ref}). Mission heights are {heights}. Return-to-home "
                      f"height {rth:.1f} m above take-off (clears every waypoint)."
                      + (f" Datum: {heights}." if heights else "")),
           Block("p", f"Rig: {cfg.drone.model} with {cfg.camera.name} "
                      f"({cfg.camera.width_px}x{cfg.camera.height_px} px, "
                      f"{cfg.camera.focal_mm:g} mm); cruise {_speed(cfg):g} m/s; "
                      f"{cfg.drone.capture_s:g} s per photo.")]
    rows = [["drone", "take-off lat", "take-off lon", "take-off height", "batteries",
             "flight time", "with swaps"]]
    for d in routes.drones:
        ps = [p for p in any_plans if p.drone == d.id]
        if not ps:
            continue
        a = ps[0]
        h = (f"{a.airport_height(ELLIPSOID):.2f} m ellipsoid" if frame.knows(ELLIPSOID)
             and cfg.geo.height_ref == "ellipsoid" else
             f"{a.airport_height(AMSL):.2f} m AMSL" if frame.knows(AMSL) else
             f"{a.airport_enu[2]:.2f} m above origin")
        rows.append([d.id, f"{a.airport_lat:.7f}", f"{a.airport_lon:.7f}", h,
                     str(len(d.sorties)), _clock(d.duration_s), _clock(d.total_time_s)])
    out += [Block("h2", "Take-off points"), Block("table", rows=rows)]

    out.append(Block("h2", "Order of flights"))
    out.append(Block("p", "Drones fly in parallel from T+0; each drone flies its batteries in "
                          "order, swapping the battery on its take-off point between them "
                          f"({routes.drones[0].battery_swap_s:g} s planned per swap)."
                     if routes.drones else "No drone."))
    head = ["drone", "battery", "start", "flight time", "photos", "waypoints"] + \
        [f"{f} file" for f in fmts]
    rows = [head]
    for d in routes.drones:
        t = d.battery_swap_s if d.initial_swap else 0.0
        for k, s in enumerate(d.sorties):
            name = next(p.name for p in any_plans if p.drone == d.id and p.sortie == k + 1)
            by_fmt = {f: next(p for p in plans[f] if p.name == name) for f in fmts}
            wps = "/".join(str(len(by_fmt[f].points)) for f in fmts)
            rows.append([d.id, f"{k + 1} of {len(d.sorties)}", f"T+{_clock(t)}",
                         _clock(s.duration_s), str(by_fmt[fmts[0]].n_photos), wps]
                        + [files[(f, name)] for f in fmts])
            t += s.duration_s + d.battery_swap_s
    out.append(Block("table", rows=rows))
    out.append(Block("p", "Waypoints are listed per format in the order of the file columns."))

    out.append(Block("h2", "App limits, checked at export"))
    rows = [["format", "app", "waypoints allowed", "in the files", "min spacing",
             "closest pair", "max actions / waypoint", "photos merged", "largest photo shift"]]
    for f in fmts:
        lim = format_limits(cfg, f)
        n = [len(p.points) for p in plans[f]]
        gaps = [float(np.linalg.norm(np.diff([q.enu for q in p.points], axis=0), axis=1).min())
                for p in plans[f] if len(p.points) > 1]
        merged = sum(len(q.shots) - 1 for p in plans[f] for q in p.points if len(q.shots) > 1)
        shift = max((s.offset_m for p in plans[f] for q in p.points for s in q.shots),
                    default=0.0)
        top = "no limit" if lim.max_waypoints >= 10**9 else str(lim.max_waypoints)
        acts = max((len(q.shots) * lim.actions_per_shot for p in plans[f] for q in p.points),
                   default=0)
        rows.append([f, lim.app, f"{lim.min_waypoints}-{top}", f"{min(n)}-{max(n)}",
                     f"{lim.min_spacing_m:g} m", f"{min(gaps):.2f} m" if gaps else "-",
                     f"{acts} of {lim.max_actions or 'any'}", str(merged), f"{shift:.2f} m"])
    out.append(Block("table", rows=rows))

    out.append(Block("h2", "Settings to make in each app"))
    finish = {p.finish for p in any_plans}
    for f in fmts:
        out.append(Block("p", APPS.get(f, f)))
        out.append(Block("ul", rows=[[s] for s in _settings(f, cfg, rth, finish)]))
    return out


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|")


def to_markdown(blocks: list[Block]) -> str:
    lines: list[str] = []
    for b in blocks:
        if b.kind == "h1":
            lines += [f"# {b.text}", ""]
        elif b.kind == "h2":
            lines += [f"## {b.text}", ""]
        elif b.kind == "p":
            lines += [b.text, ""]
        elif b.kind == "ul":
            lines += [f"- {r[0]}" for r in b.rows or []] + [""]
        elif b.kind == "table":
            rows = b.rows or []
            lines.append("| " + " | ".join(_md_cell(c) for c in rows[0]) + " |")
            lines.append("|" + "---|" * len(rows[0]))
            lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows[1:]]
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


CSS = ("body{font-family:sans-serif;margin:2em;max-width:75em}table{border-collapse:collapse;"
       "margin:.5em 0 1em}td,th{border:1px solid #999;padding:.25em .5em;text-align:left}"
       "th{background:#eee}@media print{body{margin:0}}")


def to_html(blocks: list[Block]) -> str:
    e = html.escape
    title = next((b.text for b in blocks if b.kind == "h1"), "Flight card")
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{e(title)}</title><style>{CSS}</style></head><body>"]
    for b in blocks:
        if b.kind in ("h1", "h2", "p"):
            parts.append(f"<{b.kind}>{e(b.text)}</{b.kind}>")
        elif b.kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{e(r[0])}</li>" for r in b.rows or []) + "</ul>")
        elif b.kind == "table":
            rows = b.rows or []
            head = "".join(f"<th>{e(c)}</th>" for c in rows[0])
            body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>"
                           for r in rows[1:])
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
