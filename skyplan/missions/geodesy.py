"""Local ENU <-> WGS84 about the workspace origin, and the height references missions use.

The ENU frame is tangent at the origin (``geo.lat_deg``, ``geo.lon_deg``, ``geo.height_m``);
the conversion goes ENU -> ECEF -> geodetic with pymap3d (vectorised, WGS84 ellipsoid), so
the Earth's curvature is accounted for (8 cm of drop at 1 km from the origin).

Heights. pymap3d returns the geodetic height in the *same reference as the origin height*:
ellipsoidal when ``geo.height_ref`` is "ellipsoid"; when it is "amsl" the result is the origin's
AMSL height plus the ellipsoidal height difference, which differs from true AMSL only by the
change of the geoid undulation across the site (millimetres to a few centimetres per km).
Without a geoid model skyplan cannot convert between ellipsoidal and AMSL heights: that needs
``export.geoid_undulation_m`` (N at the origin, N = ellipsoidal - AMSL), treated as constant
over the site. Formats that need the other reference refuse with a ConfigError when N is unset.
Take-off-relative heights (the default) need neither: they are h(waypoint) - h(take-off).
"""

from __future__ import annotations

import numpy as np
import pymap3d

from skyplan.config.core import GeoConfig
from skyplan.errors import ConfigError

# Height references a mission file can use for its altitudes.
TAKEOFF = "takeoff"      # above the take-off point (the airport)
ELLIPSOID = "ellipsoid"  # above the WGS84 ellipsoid
AMSL = "amsl"            # above mean sea level (geoid, EGM96 in DJI/KML terms)
ORIGIN = "origin"        # above the workspace origin (ground level of the site)
HEIGHT_REFS = (TAKEOFF, ELLIPSOID, AMSL, ORIGIN)


class GeoFrame:
    """The workspace's geodetic frame: ENU <-> (lat, lon, h) and height references."""

    def __init__(self, geo: GeoConfig, undulation_m: float | None = None):
        self.lat0 = float(geo.lat_deg)
        self.lon0 = float(geo.lon_deg)
        self.h0 = float(geo.height_m)
        self.ref = geo.height_ref
        self.undulation_m = undulation_m

    # ENU <-> geodetic (height in the origin's own reference) -----------------------------
    def to_geodetic(self, enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ENU points (N, 3) -> latitude deg, longitude deg, height (origin's reference)."""
        enu = np.atleast_2d(np.asarray(enu, dtype=float))
        lat, lon, h = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2],
                                           self.lat0, self.lon0, self.h0, deg=True)
        return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)

    def to_enu(self, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Latitude, longitude deg and height (origin's reference) -> ENU points (N, 3)."""
        e, n, u = pymap3d.geodetic2enu(np.asarray(lat, float), np.asarray(lon, float),
                                       np.asarray(h, float), self.lat0, self.lon0, self.h0,
                                       deg=True)
        return np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=1)

    # height references ---------------------------------------------------------------------
    def knows(self, ref: str) -> bool:
        """Whether heights in ``ref`` can be produced without a geoid model."""
        if ref in (TAKEOFF, ORIGIN) or ref == self.ref:
            return True
        return self.undulation_m is not None

    def _shift(self, ref: str, what: str) -> float:
        """Offset to add to an origin-reference height to express it in ``ref``."""
        if ref == self.ref:
            return 0.0
        if self.undulation_m is None:
            raise ConfigError(
                f"{what} needs {ref} heights but the origin height is {self.ref} and no geoid "
                "undulation is set", "export.geoid_undulation_m",
                "set export.geoid_undulation_m (N at the origin) or use "
                "export.height_mode: relative")
        n = float(self.undulation_m)
        return n if ref == ELLIPSOID else -n  # ellipsoid = amsl + N

    def height_in(self, h: np.ndarray, ref: str, takeoff_h: float, what: str = "export"
                  ) -> np.ndarray:
        """Origin-reference heights ``h`` expressed in ``ref`` (take-off height given)."""
        h = np.asarray(h, dtype=float)
        if ref == TAKEOFF:
            return h - takeoff_h
        if ref == ORIGIN:
            return h - self.h0
        return h + self._shift(ref, what)

    def height_from(self, alt: np.ndarray, ref: str, takeoff_h: float | None,
                    what: str = "mission") -> np.ndarray:
        """Heights ``alt`` given in ``ref`` -> origin-reference heights (inverse of height_in)."""
        alt = np.asarray(alt, dtype=float)
        if ref == TAKEOFF:
            if takeoff_h is None:
                raise ConfigError(f"{what}: take-off-relative heights need the take-off point",
                                  None, "pass the airport position")
            return alt + takeoff_h
        if ref == ORIGIN:
            return alt + self.h0
        return alt - self._shift(ref, what)


def local_path_length(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> float:
    """3D length of a geodetic polyline (heights in any one reference), via a local ENU frame."""
    lat, lon, alt = (np.asarray(a, dtype=float) for a in (lat, lon, alt))
    if lat.size < 2:
        return 0.0
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, lat[0], lon[0], alt[0], deg=True)
    pts = np.stack([e, n, u], axis=1)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def local_segments(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
    """Lengths of each segment of a geodetic polyline (N-1,), in metres."""
    lat, lon, alt = (np.asarray(a, dtype=float) for a in (lat, lon, alt))
    if lat.size < 2:
        return np.zeros(0)
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, lat[0], lon[0], alt[0], deg=True)
    return np.linalg.norm(np.diff(np.stack([e, n, u], axis=1), axis=0), axis=1)
