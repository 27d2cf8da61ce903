"""routes.json sorties -> mission plans: one file per battery sortie, within each app's limits.

Per sortie: a leading / trailing transit waypoint on the ground at the airport (within
``export.airport_tolerance_m`` horizontally, lower than ``drone.min_altitude_m`` above it) is the
take-off / landing point itself: the file's take-off and landing carry it. Every other waypoint
becomes a mission waypoint, in order, except that consecutive waypoints closer than the app's
minimum spacing are *merged* into one: the merged waypoint sits at one point of the group (its
first viewpoint if every chord from and to it stays clear, else the first that does: a later
viewpoint, then a transit point) and carries every photo of the group, each with its own
heading and gimbal pitch (several yaw/gimbal/photo actions at one waypoint). Merging repeats
until every pair of consecutive waypoints is at least the spacing apart. No photo is dropped;
a photo moves by its recorded ``Shot.offset_m`` (< twice the spacing), and the chords that
replace merged stretches are re-checked for clearance at export (``merged_segments``). A
sortie that still breaks the app's limits (waypoint count, actions per waypoint, speed) is
refused, never split or cut.
The return-home height is the highest waypoint of the whole plan above the take-off point
(every structure viewed from above lies below it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InfeasibleError, InputError, SafetyError
from skyplan.formats.routes import DroneRoute, Routes, Sortie
from skyplan.missions.geodesy import GeoFrame
from skyplan.missions.model import MissionPlan, PlanPoint, Shot

Clearance = Callable[[np.ndarray, np.ndarray], np.ndarray]  # segments a, b -> bool each


@dataclass(frozen=True)
class Limits:
    """What one app accepts in one mission file (sources in docs/formats.md)."""

    app: str
    min_waypoints: int = 1
    max_waypoints: int = 10**9
    min_spacing_m: float = 0.0
    max_actions: int | None = None   # actions per waypoint
    actions_per_shot: int = 3        # rotate, tilt / gimbal, photo
    max_speed_mps: float | None = None


def format_limits(cfg: SkyplanConfig, fmt: str) -> Limits:
    """The app limits a format's files are held to (previews have none)."""
    e = cfg.export
    if fmt == "dji-wpml":
        return Limits("DJI Pilot 2 / FlightHub 2", 2, e.dji_max_waypoints, e.dji_min_spacing_m,
                      None, 3, 15.0)
    if fmt == "litchi-csv":
        return Limits("Litchi", 2, e.litchi_max_waypoints, e.litchi_min_spacing_m, 15, 3, 15.0)
    if fmt in ("qgc-plan", "mavlink-wpl"):
        return Limits("QGroundControl / MAVLink autopilot", 1, e.mavlink_max_waypoints,
                      e.mavlink_min_spacing_m, None, 2, None)
    return Limits(f"{fmt} preview")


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


def merge_close(points: list[PlanPoint], spacing: float,
                clear: Clearance | None = None) -> list[PlanPoint]:
    """Merge consecutive waypoints closer than ``spacing`` (see the module docstring).

    With ``clear`` (segments a, b -> bool per segment: keeps the safety distance), each merged
    group sits at one of its photo points chosen so that every chord between consecutive
    waypoints is clear (:func:`_choose_bases`), so a merge never swaps a validated segment for
    an unsafe chord where a safe choice exists.
    """
    if spacing <= 0 or len(points) < 2:
        return points
    while True:
        groups: list[list[PlanPoint]] = [[points[0]]]
        for p in points[1:]:
            g = groups[-1]
            anchor = next((q for q in g if q.photo), g[0])
            if np.linalg.norm(p.enu - anchor.enu) < spacing:
                g.append(p)
            else:
                groups.append([p])
        if len(groups) == len(points):
            return points
        bases = _choose_bases([_bases(g) for g in groups], clear)
        points = [_merged(g, b) for g, b in zip(groups, bases, strict=True)]


def _choose_bases(cands: list[list[PlanPoint]], clear: Clearance | None) -> list[PlanPoint]:
    """One point per group, in order of preference, such that every chord between consecutive
    chosen points is clear (dynamic programming over the groups' candidates); the first
    candidates when ``clear`` is None or no such choice exists (export's re-check refuses)."""
    first = [c[0] for c in cands]
    if clear is None or all(len(c) == 1 for c in cands):
        return first
    ok_prev = np.ones(len(cands[0]), bool)
    back: list[np.ndarray] = []
    for prev, cur in zip(cands[:-1], cands[1:], strict=True):
        a = np.repeat([p.enu for p in prev], len(cur), axis=0)
        b = np.tile([q.enu for q in cur], (len(prev), 1))
        link = np.asarray(clear(a, b), bool).reshape(len(prev), len(cur)) & ok_prev[:, None]
        ok_prev = link.any(axis=0)
        back.append(np.argmax(link, axis=0))        # the most preferred feasible predecessor
        if not ok_prev.any():
            return first
    k = int(np.argmax(ok_prev))
    out = [cands[-1][k]]
    for g in range(len(cands) - 2, -1, -1):
        k = int(back[g][k])
        out.append(cands[g][k])
    return out[::-1]


def _bases(group: list[PlanPoint]) -> list[PlanPoint]:
    """The points a merged group may sit at, in order of preference: its photo points, then
    its other (transit) points — a bend of the path around an obstacle may be the one place
    from which both chords clear it."""
    return [q for q in group if q.photo] + [q for q in group if not q.photo]


def _merged(group: list[PlanPoint], base: PlanPoint) -> PlanPoint:
    if len(group) == 1:
        return group[0]
    shots = [Shot(s.viewpoint_id, s.heading_deg, s.pitch_deg,
                  round(float(s.offset_m + np.linalg.norm(q.enu - base.enu)), 4))
             for q in group for s in q.shots]
    return PlanPoint(enu=base.enu, lat=base.lat, lon=base.lon, h=base.h,
                     heading_deg=base.heading_deg, pitch_deg=base.pitch_deg,
                     speed_mps=base.speed_mps, route_index=group[0].route_index, shots=shots,
                     route_last=max(q.route_last if q.route_last >= 0 else q.route_index
                                    for q in group))


def merged_segments(plan: MissionPlan, sortie: Sortie) -> tuple[np.ndarray, np.ndarray]:
    """Segments (a, b) of the plan that are not segments of the validated route: the chords
    flown where waypoints were merged (empty when nothing was merged)."""
    pos = np.array([w.position for w in sortie.waypoints], float)
    a, b = [], []
    for p, q in zip(plan.points[:-1], plan.points[1:], strict=True):
        last = p.route_last if p.route_last >= 0 else p.route_index
        same = (q.route_index == last + 1 and np.allclose(p.enu, pos[last])
                and np.allclose(q.enu, pos[q.route_index]))
        if not same:
            a.append(p.enu)
            b.append(q.enu)
    return np.array(a, float).reshape(-1, 3), np.array(b, float).reshape(-1, 3)


def check_limits(plan: MissionPlan, lim: Limits, fmt: str) -> None:
    """Refuse (InfeasibleError) a file its app would reject."""
    where = f"{fmt} {plan.name}"
    n = len(plan.points)
    fix = (f"set export.{fmt.split('-')[0]}_max_waypoints if your {lim.app} version allows "
           "more, shorten the sorties (routing) or drop this format from export.formats")
    if n < lim.min_waypoints:
        raise InfeasibleError(f"{plan.title} has {n} waypoint(s) after merging; {lim.app} "
                              f"needs at least {lim.min_waypoints}", where,
                              f"drop {fmt} from export.formats for this plan")
    if n > lim.max_waypoints:
        raise InfeasibleError(f"{plan.title} has {n} waypoints; {lim.app} allows at most "
                              f"{lim.max_waypoints} per mission", where, fix)
    if n > 1 and lim.min_spacing_m > 0:
        gaps = np.linalg.norm(np.diff([p.enu for p in plan.points], axis=0), axis=1)
        if gaps.min() < lim.min_spacing_m - 1e-9:
            raise InfeasibleError(f"{plan.title}: waypoints {int(gaps.argmin())} and "
                                  f"{int(gaps.argmin()) + 1} are {gaps.min():.3f} m apart, "
                                  f"{lim.app} needs {lim.min_spacing_m} m", where,
                                  "report this: merging should have prevented it")
    if lim.max_actions is not None:
        worst = max(len(p.shots) * lim.actions_per_shot for p in plan.points)
        if worst > lim.max_actions:
            raise InfeasibleError(f"{plan.title}: a merged waypoint needs {worst} actions; "
                                  f"{lim.app} allows {lim.max_actions}", where,
                                  f"viewpoints closer than {lim.min_spacing_m} m are too many "
                                  "there; lower planning.overlap or drop this format")
    if lim.max_speed_mps is not None and plan.speed_mps > lim.max_speed_mps:
        raise InfeasibleError(f"{plan.title}: speed {plan.speed_mps:g} m/s above {lim.app}'s "
                              f"{lim.max_speed_mps:g} m/s", where, "lower export.speed_mps")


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
    pts = []
    for i, w in enumerate(wps):
        heading = float(np.mod(w.yaw_deg, 360.0))
        shots = ([Shot(int(w.viewpoint_id), heading, float(w.pitch_deg))]
                 if w.viewpoint_id is not None else [])
        pts.append(PlanPoint(enu=enu[i], lat=float(lat[i]), lon=float(lon[i]), h=float(h[i]),
                             heading_deg=heading, pitch_deg=float(w.pitch_deg), speed_mps=speed,
                             route_index=lo + i, shots=shots))
    return pts, airport


def site_fence(routes: Routes, frame: GeoFrame, margin: float
               ) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """The site bounds as a geofence polygon (the ENU box around every waypoint and airport,
    ``margin`` beyond them; lat, lon corners counter-clockwise) and the airports (rally points)."""
    pts = np.array([w.position for d in routes.drones for s in d.sorties for w in s.waypoints]
                   + [d.airport for d in routes.drones], float)
    lo, hi = pts[:, :2].min(axis=0) - margin, pts[:, :2].max(axis=0) + margin
    corners = np.array([[lo[0], lo[1], 0.0], [hi[0], lo[1], 0.0], [hi[0], hi[1], 0.0],
                        [lo[0], hi[1], 0.0]])
    lat, lon, _ = frame.to_geodetic(corners)
    alat, alon, _ = frame.to_geodetic(np.array([d.airport for d in routes.drones], float))
    return ([(float(a), float(b)) for a, b in zip(lat, lon, strict=True)],
            [(float(a), float(b)) for a, b in zip(alat, alon, strict=True)])


def build_plans(routes: Routes, cfg: SkyplanConfig, fmt: str, frame: GeoFrame,
                clear: Clearance | None = None) -> list[MissionPlan]:
    """Every mission file of one format: one per drone and sortie, checked against the app's
    limits (InfeasibleError before anything is written); ``clear`` guides merging
    (:func:`merge_close`)."""
    lim = format_limits(cfg, fmt)
    plans: list[MissionPlan] = []
    top = max(float(w.position[2]) for d in routes.drones for s in d.sorties
              for w in s.waypoints)
    fence, rally = site_fence(routes, frame, cfg.export.geofence_margin_m)
    for d in routes.drones:
        for k in range(len(d.sorties)):
            pts, airport = sortie_points(d, k, cfg, frame)
            alat, alon, ah = frame.to_geodetic(airport[None])
            last = pts[-1]
            above = np.hypot(*(last.enu[:2] - airport[:2])) <= cfg.export.airport_tolerance_m
            finish = "land" if (cfg.export.finish == "auto" and above) else "rth"
            plan = MissionPlan(
                drone=d.id, sortie=k + 1, n_sorties=len(d.sorties), airport_enu=airport,
                airport_lat=float(alat[0]), airport_lon=float(alon[0]), airport_h=float(ah[0]),
                points=merge_close(pts, lim.min_spacing_m, clear), finish=finish, frame=frame,
                speed_mps=pts[0].speed_mps, capture_s=cfg.drone.capture_s,
                yaw_rate_dps=cfg.drone.yaw_rate_dps, takeoff_climb_m=cfg.export.takeoff_climb_m,
                airport_tolerance_m=cfg.export.airport_tolerance_m,
                rth_height_rel=max(top - float(airport[2]), 2.0), fence=fence, rally=rally)
            check_limits(plan, lim, fmt)
            plans.append(plan)
    return plans
