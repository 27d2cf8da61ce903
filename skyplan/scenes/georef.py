"""Real site coordinates: a mesh in a projected CRS, or a local mesh at a given WGS84 origin.

``init --scene MESH --crs EPSG:XXXX`` reads vertex x, y as easting / northing of that CRS (pyproj)
and z as heights in ``--heights`` (amsl or ellipsoid). Each vertex goes projected -> WGS84
latitude / longitude (pyproj) -> the local ENU frame about the site origin (pymap3d), so the
projection's scale factor and grid convergence are undone exactly and a point planned in ENU
comes out of every mission file at the mesh's true position. The origin is the centre of the
mesh's x, y bounding box at the height that puts its lowest point at ENU z = 0.
``--origin LAT,LON,ALT`` places a local (metric, z-up) mesh: it is re-centred as any import and
its ENU origin is that point. The transform is kept in ``scene/scene.json`` (``georef``) and
:func:`enu_to_source` maps ENU outputs back to the mesh's own coordinates.

Geoid: with PROJ's EGM96 grid installed (Debian ``proj-data``, see scripts/sysdeps.sh) the
undulation N = ellipsoidal - AMSL height at the origin is computed offline (:func:`undulation`);
without it N is unknown and the files say which datum their heights are in.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pymap3d

from skyplan.errors import InputError

PROJ_GRID_DIRS = ("/usr/share/proj",)  # Debian proj-data: us_nga_egm96_15 / egm96_15.gtx
WGS84_3D = "EPSG:4979"
WGS84_EGM96 = "EPSG:4326+5773"


def _pyproj():
    try:
        import pyproj
    except ImportError as err:  # pragma: no cover - a declared dependency
        raise InputError("pyproj is not installed", "--crs", "pip install pyproj") from err
    for d in PROJ_GRID_DIRS:
        if Path(d).is_dir() and d not in getattr(_pyproj, "added", ()):
            pyproj.datadir.append_data_dir(d)
            _pyproj.added = (*getattr(_pyproj, "added", ()), d)
    return pyproj


def parse_crs(text: str):
    """A projected CRS in metres (its horizontal part, for a compound CRS), or InputError."""
    pyproj = _pyproj()
    try:
        crs = pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError as err:
        raise InputError(f"unknown CRS '{text}' ({err})", "--crs",
                         "give an EPSG code such as EPSG:28992 or EPSG:32632") from err
    horiz = crs.sub_crs_list[0] if crs.is_compound else crs
    units = {a.unit_name for a in horiz.axis_info[:2]}
    if not horiz.is_projected or not units <= {"metre", "meter"}:
        raise InputError(f"CRS '{text}' is not a projected CRS in metres ({horiz.name})",
                         "--crs", "reproject the mesh to a UTM zone or a national grid first")
    return horiz


def parse_origin(text: str) -> tuple[float, float, float]:
    """'LAT,LON,ALT' -> floats in range, or InputError."""
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError as err:
        raise InputError(f"origin '{text}' is not LAT,LON,ALT", "--origin",
                         "e.g. --origin 52.0116,4.3571,1.2") from err
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and np.isfinite(alt)):
        raise InputError(f"origin '{text}' is out of range", "--origin",
                         "latitude -90..90, longitude -180..180 degrees")
    return lat, lon, alt


def projected_to_enu(v: np.ndarray, crs_text: str, heights: str) -> tuple[np.ndarray, dict]:
    """Projected vertices (N, 3) -> ENU vertices and the ``georef`` record (see module doc)."""
    horiz = parse_crs(crs_text)
    pyproj = _pyproj()
    to_geo = pyproj.Transformer.from_crs(horiz, "EPSG:4326", always_xy=True)
    lon, lat = to_geo.transform(v[:, 0], v[:, 1])
    lo, hi = v.min(axis=0), v.max(axis=0)
    cx, cy = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])
    lon0, lat0 = to_geo.transform(cx, cy)
    h0 = float(lo[2])
    e, n, u = pymap3d.geodetic2enu(lat, lon, v[:, 2], lat0, lon0, h0, deg=True)
    enu = np.column_stack([e, n, u])
    dz = float(enu[:, 2].min())  # moving the origin up its own normal shifts u only
    enu[:, 2] -= dz
    h0 += dz
    code = horiz.to_authority()
    return enu, {"kind": "projected", "crs": ":".join(code) if code else horiz.to_wkt(),
                 "crs_name": horiz.name, "heights": heights,
                 "origin": {"lat_deg": float(lat0), "lon_deg": float(lon0), "height_m": h0},
                 "origin_projected": [float(cx), float(cy), h0],
                 "method": "projected -> WGS84 lat/lon (pyproj) -> ENU about origin (pymap3d)"}


def local_georef(shift: np.ndarray, origin: tuple[float, float, float] | None,
                 heights: str) -> dict:
    """The ``georef`` record of a re-centred local mesh (ENU = mesh + shift)."""
    rec = {"kind": "local", "mesh_shift": [float(x) for x in shift], "heights": heights}
    if origin is not None:
        rec["origin"] = {"lat_deg": origin[0], "lon_deg": origin[1], "height_m": origin[2]}
    return rec


def enu_to_source(georef: dict, enu: np.ndarray) -> np.ndarray:
    """ENU points (N, 3) -> the imported mesh's own coordinates (projected CRS, or local)."""
    enu = np.atleast_2d(np.asarray(enu, float))
    if georef.get("kind") == "local":
        return enu - np.asarray(georef["mesh_shift"], float)
    o = georef["origin"]
    lat, lon, h = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], o["lat_deg"],
                                       o["lon_deg"], o["height_m"], deg=True)
    pyproj = _pyproj()
    to_crs = pyproj.Transformer.from_crs("EPSG:4326", georef["crs"], always_xy=True)
    x, y = to_crs.transform(lon, lat)
    return np.column_stack([x, y, h])


def undulation(lat: float, lon: float) -> float | None:
    """EGM96 geoid undulation N (m) at a point from PROJ's offline grid; None without it."""
    pyproj = _pyproj()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = pyproj.Transformer.from_crs(WGS84_3D, WGS84_EGM96, always_xy=True,
                                            only_best=True)
            _, _, amsl = t.transform(lon, lat, 0.0, errcheck=True)
    except (pyproj.exceptions.ProjError, pyproj.exceptions.CRSError):
        return None
    if "ballpark" in t.description.lower() or not np.isfinite(amsl):
        return None
    return float(-amsl)
