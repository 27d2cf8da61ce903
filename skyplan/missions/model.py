"""What the mission writers take (MissionPlan) and what the readers give back (Mission).

A *plan* is one file: one battery sortie, its waypoints in ENU and WGS84, the airport, the
take-off and how it ends. A waypoint carries the *shots* taken there (one per viewpoint: the
heading and gimbal pitch of each photo; several when co-located viewpoints were merged into one
waypoint for an app's minimum spacing). A *mission* is what a reader parsed back from a file,
in the file's own terms (lat, lon, altitude in the file's height reference).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skyplan.errors import InputError
from skyplan.missions.geodesy import ORIGIN, TAKEOFF, GeoFrame

# file names: A_sortie01of03.kmz (one file per battery sortie)
NAME_RE = re.compile(r"^(?P<drone>.+)_sortie(?P<s>\d+)of(?P<ns>\d+)$")


def safe_id(drone: str) -> str:
    """Drone id made safe for file names."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", drone)


@dataclass
class Shot:
    """One photo at a waypoint: the aircraft heading and gimbal pitch it is taken with."""

    viewpoint_id: int | None
    heading_deg: float  # [0, 360), 0 = north, clockwise
    pitch_deg: float    # gimbal, 0 = horizon, -90 = nadir
    offset_m: float = 0.0  # distance from the planned viewpoint to the waypoint flown


@dataclass
class PlanPoint:
    """One waypoint to fly (ENU and geodetic; height in the origin's reference)."""

    enu: np.ndarray
    lat: float
    lon: float
    h: float
    heading_deg: float  # heading on arrival [0, 360): the first shot's
    pitch_deg: float    # gimbal pitch on arrival: the first shot's
    speed_mps: float
    route_index: int    # index in the routes.json sortie's waypoint list (first merged one)
    shots: list[Shot] = field(default_factory=list)
    route_last: int = -1  # last routes.json index merged into this waypoint (-1: route_index)

    @property
    def photo(self) -> bool:
        return bool(self.shots)

    @property
    def viewpoint_id(self) -> int | None:
        return self.shots[0].viewpoint_id if self.shots else None


@dataclass
class MissionPlan:
    """One mission file: one battery sortie of one drone."""

    drone: str
    sortie: int          # 1-based
    n_sorties: int
    airport_enu: np.ndarray
    airport_lat: float
    airport_lon: float
    airport_h: float     # origin reference
    points: list[PlanPoint]
    finish: str          # "land" (in place, above the airport) or "rth"
    frame: GeoFrame
    speed_mps: float
    capture_s: float
    yaw_rate_dps: float
    takeoff_climb_m: float = 3.0
    airport_tolerance_m: float = 1.0
    rth_height_rel: float = 20.0  # return-home height above take-off: the plan's highest point
    fence: list[tuple[float, float]] = field(default_factory=list)  # site bounds (lat, lon)
    rally: list[tuple[float, float]] = field(default_factory=list)  # every drone's airport

    @property
    def name(self) -> str:
        return f"{safe_id(self.drone)}_sortie{self.sortie:02d}of{self.n_sorties:02d}"

    @property
    def title(self) -> str:
        return f"drone {self.drone}, sortie {self.sortie} of {self.n_sorties}"

    @property
    def n_photos(self) -> int:
        return sum(len(p.shots) for p in self.points)

    @property
    def lat(self) -> np.ndarray:
        return np.array([p.lat for p in self.points])

    @property
    def lon(self) -> np.ndarray:
        return np.array([p.lon for p in self.points])

    def heights(self, ref: str, what: str = "export") -> np.ndarray:
        """Waypoint heights in ``ref`` (takeoff / ellipsoid / amsl / origin)."""
        return self.frame.height_in(np.array([p.h for p in self.points]), ref, self.airport_h,
                                    what)

    def airport_height(self, ref: str, what: str = "export") -> float:
        return float(self.frame.height_in(np.array([self.airport_h]), ref, self.airport_h,
                                          what)[0])

    def takeoff_alt_rel(self) -> float:
        """Take-off climb above the airport: the first waypoint's height when it is right above
        the airport (the climb is then the planned segment), else a short climb."""
        first = self.points[0]
        rel = float(self.heights(TAKEOFF)[0])
        if np.hypot(*(first.enu[:2] - self.airport_enu[:2])) <= self.airport_tolerance_m:
            return max(rel, 1.0)
        return float(np.clip(min(rel, self.takeoff_climb_m), 1.0, None))


@dataclass
class MissionItem:
    """One item read back from a mission file."""

    kind: str                        # "waypoint", "takeoff", "land", "rth"
    lat: float
    lon: float
    alt: float                       # in Mission.height_ref (nan where the file has none)
    heading_deg: float | None = None
    gimbal_pitch_deg: float | None = None
    gimbal_yaw_deg: float | None = None  # absolute, from north
    speed_mps: float | None = None
    viewpoint_id: int | None = None  # the first shot's, where the file records it
    shots: list[Shot] = field(default_factory=list)

    @property
    def photo(self) -> bool:
        return bool(self.shots)

    def add_shot(self, viewpoint_id: int | None = None) -> Shot:
        """Record a photo taken with the item's current heading and gimbal pitch."""
        s = Shot(viewpoint_id, float(self.heading_deg or 0.0), float(self.gimbal_pitch_deg or 0.0))
        self.shots.append(s)
        if len(self.shots) == 1 and viewpoint_id is not None:
            self.viewpoint_id = viewpoint_id
        return s


@dataclass
class Mission:
    """A mission read back from a file (one per sortie; fleet overviews hold many)."""

    format: str
    drone: str | None
    sortie: int | None
    n_sorties: int | None
    height_ref: str = TAKEOFF
    home: tuple[float, float, float] | None = None  # lat, lon, alt (alt in height_ref or nan)
    items: list[MissionItem] = field(default_factory=list)
    finish: str | None = None
    meta: dict = field(default_factory=dict)

    @property
    def waypoints(self) -> list[MissionItem]:
        return [i for i in self.items if i.kind == "waypoint"]

    @property
    def n_photos(self) -> int:
        return sum(len(i.shots) for i in self.items)

    def waypoint_enu(self, frame: GeoFrame, airport_enu: np.ndarray | None = None) -> np.ndarray:
        """Waypoint positions in the workspace's ENU frame (take-off = the airport)."""
        wps = self.waypoints
        lat = np.array([w.lat for w in wps])
        lon = np.array([w.lon for w in wps])
        alt = np.array([w.alt for w in wps])
        takeoff_h = None
        if airport_enu is not None:
            takeoff_h = float(frame.to_geodetic(np.asarray(airport_enu, float)[None])[2][0])
        h = frame.height_from(alt, self.height_ref, takeoff_h, self.format)
        return frame.to_enu(lat, lon, h)


def parse_name(stem: str) -> dict:
    """drone / sortie fields from a mission file's stem (empty when it does not match)."""
    m = NAME_RE.match(stem)
    if not m:
        return {}
    return {"drone": m["drone"], "sortie": int(m["s"]), "n_sorties": int(m["ns"])}


__all__ = ["Shot", "PlanPoint", "MissionPlan", "MissionItem", "Mission", "parse_name", "safe_id",
           "ORIGIN", "TAKEOFF"]


def read_lines(path: Path, what: str) -> list[str]:
    """The non-blank lines of a text mission file; an unreadable one is one clear error."""
    try:
        return [ln for ln in Path(path).read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"unreadable {what} ({err})", str(path), "check the file") from err
