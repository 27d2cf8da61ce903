"""What `skyplan inspect` reports about a mission read back from a file."""

from __future__ import annotations

import numpy as np

from skyplan.missions.geodesy import TAKEOFF, local_segments
from skyplan.missions.model import Mission, MissionItem


def _path(m: Mission) -> list[MissionItem]:
    """Take-off (or home), the waypoints, and the landing / home point, in order."""
    items = [i for i in m.items if i.kind in ("takeoff", "waypoint", "land")
             and np.isfinite(i.lat)]
    start = None
    if m.home is not None:
        alt = 0.0 if m.height_ref == TAKEOFF else m.home[2]
        start = MissionItem("takeoff", m.home[0], m.home[1], alt)
    if (not items or items[0].kind != "takeoff") and start is not None:
        items.insert(0, start)
    if m.finish == "rth" and items:
        home = start or (items[0] if items[0].kind == "takeoff" else None)
        if home is not None:
            items.append(MissionItem("land", home.lat, home.lon, home.alt))
    return items


def summarize(m: Mission, default_speed_mps: float = 5.0, capture_s: float = 2.0) -> dict:
    """Drone, counts, length, altitude range and a duration estimate of one mission.

    Duration = each segment at the speed of the waypoint flown to (the file's speed, else
    ``default_speed_mps``) plus ``capture_s`` per photo; take-off and landing time excluded.
    """
    path = _path(m)
    wps = m.waypoints
    lat = np.array([i.lat for i in path])
    lon = np.array([i.lon for i in path])
    alt = np.array([0.0 if not np.isfinite(i.alt) else i.alt for i in path])
    seg = local_segments(lat, lon, alt)
    speeds = np.array([i.speed_mps or default_speed_mps for i in path[1:]], dtype=float)
    flight_s = float((seg / np.maximum(speeds, 1e-6)).sum()) if seg.size else 0.0
    walt = np.array([w.alt for w in wps], dtype=float)
    label = short = ""
    if m.sortie is not None:
        label, short = f"sortie {m.sortie} of {m.n_sorties}", f"{m.sortie}/{m.n_sorties}"
    return {
        "format": m.format, "drone": m.drone, "sortie": label, "sortie_short": short,
        "waypoints": len(wps),
        "photos": m.n_photos, "length_m": round(float(seg.sum()), 2),
        "min_alt_m": round(float(walt.min()), 2) if walt.size else None,
        "max_alt_m": round(float(walt.max()), 2) if walt.size else None,
        "height_ref": m.height_ref, "finish": m.finish,
        "duration_s": round(flight_s + capture_s * m.n_photos, 1),
    }
