"""routes.json sorties -> mission plans, split for each format's waypoint limit and spacing.

Per sortie: a leading / trailing transit waypoint on the ground at the airport (within
``export.airport_tolerance_m`` horizontally, lower than ``drone.min_altitude_m`` above it) is the
take-off / landing point itself: the file's take-off and landing carry it. Every other waypoint
becomes a mission waypoint, in order. A sortie with more waypoints than a format allows, or with
two consecutive waypoints closer than the format's minimum spacing, is split into parts flown
one after the other on the same battery: part 1 takes off, the last part lands or returns,
the parts between end hovering at their last waypoint (the next part starts there and flies the
planned straight segment to its first waypoint). No waypoint is ever dropped or moved.
The return-home height is the highest waypoint of the whole plan above the take-off point
(every structure viewed from above lies below it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError, SafetyError
from skyplan.formats.routes import DroneRoute, Routes, Sortie
from skyplan.missions.geodesy import GeoFrame
from skyplan.missions.model import MissionPlan, PlanPoint


@dataclass
class Limits:
    max_waypoints: int
    min_spacing_m: float


def format_limits(cfg: SkyplanConfig, fmt: str) -> Limits:
    """Waypoint limit and minimum spacing of a format (previews have none)."""
    e = cfg.export
    if fmt == "dji-wpml":
        return Limits(e.dji_max_waypoints, e.dji_min_spacing_m)
    if fmt == "litchi-csv":
        return Limits(e.litchi_max_waypoints, e.litchi_min_spacing_m)
    if fmt in ("qgc-plan", "mavlink-wpl"):
        return Limits(e.mavlink_max_waypoints, e.mavlink_min_spacing_m)
    return Limits(10**9, 0.0)


def check_altitudes(routes: Routes, cfg: SkyplanConfig) -> None:
    """Refuse any waypoint above the maximum altitude (SafetyError), measured both above the
    origin and above the take-off point (the airport), whichever is higher."""
    top = cfg.drone.max_altitude_m
    for d in routes.drones:
        az = float(d.airport[2])
        for k, s in enumerate(d.sorties, 1):
            for i, w in enumerate(s.waypoints):
                z = float(w.position[2])
                high = max(z, z - az)
                if not np.isfinite(high) or high > top:
                    raise SafetyError(
                        f"waypoint {i} of drone {d.id} sortie {k} is {high:.2f} m high (above "
                        f"origin or take-off), above the maximum altitude {top:g} m",
                        "routes.json",
                        "replan with a lower stand-off or raise drone.max_altitude_m if legal")


def _drone_speed(cfg: SkyplanConfig, drone_id: str) -> float:
    if cfg.export.speed_mps is not None:
        return float(cfg.export.speed_mps)
    for fd in cfg.fleet.drones:
        if fd.id == drone_id and fd.speed_mps is not None:
            return float(fd.speed_mps)
    return float(cfg.drone.speed_mps)


def _fly_range(s: Sortie, airport: np.ndarray, cfg: SkyplanConfig) -> tuple[int, int]:
    """[first, last) indices of the waypoints to fly (ground airport endpoints excluded)."""
    tol = cfg.export.airport_tolerance_m
    low = cfg.drone.min_altitude_m

    def at_ground_airport(i: int) -> bool:
        w = s.waypoints[i]
        p = np.asarray(w.position, float)
        return (w.viewpoint_id is None and np.hypot(*(p[:2] - airport[:2])) <= tol
                and p[2] - airport[2] < low)

    n = len(s.waypoints)
    lo, hi = 0, n
    if n and at_ground_airport(0):
        lo = 1
    if hi > lo and at_ground_airport(n - 1):
        hi = n - 1
    return lo, hi


def _split(points: list[PlanPoint], lim: Limits) -> list[list[PlanPoint]]:
    parts: list[list[PlanPoint]] = [[]]
    for p in points:
        cur = parts[-1]
        if cur and (len(cur) >= lim.max_waypoints
                    or np.linalg.norm(p.enu - cur[-1].enu) < lim.min_spacing_m):
            parts.append([])
            cur = parts[-1]
        cur.append(p)
    return parts


def sortie_points(d: DroneRoute, k: int, cfg: SkyplanConfig, frame: GeoFrame
                  ) -> tuple[list[PlanPoint], np.ndarray]:
    """The waypoints to fly of sortie ``k`` (0-based) of drone ``d``, and the airport ENU."""
    airport = np.asarray(d.airport, float)
    s = d.sorties[k]
    lo, hi = _fly_range(s, airport, cfg)
    if hi <= lo:
        raise InputError(f"sortie {k + 1} of drone {d.id} has no waypoint to fly",
                         "routes.json", "rerun `skyplan route`")
    wps = s.waypoints[lo:hi]
    enu = np.array([w.position for w in wps], float)
    lat, lon, h = frame.to_geodetic(enu)
    speed = _drone_speed(cfg, d.id)
    pts = [PlanPoint(enu=enu[i], lat=float(lat[i]), lon=float(lon[i]), h=float(h[i]),
                     viewpoint_id=w.viewpoint_id, heading_deg=float(np.mod(w.yaw_deg, 360.0)),
                     pitch_deg=float(w.pitch_deg), speed_mps=speed, route_index=lo + i)
           for i, w in enumerate(wps)]
    return pts, airport


def build_plans(routes: Routes, cfg: SkyplanConfig, fmt: str, frame: GeoFrame
                ) -> list[MissionPlan]:
    """Every mission file of one format: per drone, per sortie, per part."""
    lim = format_limits(cfg, fmt)
    plans: list[MissionPlan] = []
    top = max(float(w.position[2]) for d in routes.drones for s in d.sorties
              for w in s.waypoints)
    for d in routes.drones:
        for k in range(len(d.sorties)):
            pts, airport = sortie_points(d, k, cfg, frame)
            alat, alon, ah = frame.to_geodetic(airport[None])
            last = pts[-1]
            above = np.hypot(*(last.enu[:2] - airport[:2])) <= cfg.export.airport_tolerance_m
            finish = "land" if (cfg.export.finish == "auto" and above) else "rth"
            chunks = _split(pts, lim)
            for j, chunk in enumerate(chunks, 1):
                plans.append(MissionPlan(
                    drone=d.id, sortie=k + 1, n_sorties=len(d.sorties), part=j,
                    n_parts=len(chunks), airport_enu=airport, airport_lat=float(alat[0]),
                    airport_lon=float(alon[0]), airport_h=float(ah[0]), points=chunk,
                    takeoff=(j == 1), finish=finish if j == len(chunks) else "hover",
                    frame=frame, speed_mps=pts[0].speed_mps, capture_s=cfg.drone.capture_s,
                    yaw_rate_dps=cfg.drone.yaw_rate_dps,
                    takeoff_climb_m=cfg.export.takeoff_climb_m,
                    airport_tolerance_m=cfg.export.airport_tolerance_m,
                    rth_height_rel=max(top - float(airport[2]), 2.0)))
    return plans
