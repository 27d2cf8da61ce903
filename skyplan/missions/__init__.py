"""Mission files for real drones: one writer and one matched reader per format, and geodesy.

Formats (``export.formats`` names): ``dji-wpml`` (.kmz), ``qgc-plan`` (.plan), ``mavlink-wpl``
(.waypoints), ``litchi-csv`` (.csv), ``kml`` (.kml) and ``geojson`` (.geojson) previews.
``read_mission(path)`` reads any of them back (by extension, else by content).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from skyplan.errors import InputError
from skyplan.formats.fields import parsing
from skyplan.missions import dji_wpml, geojson, kml, litchi_csv, mavlink_wpl, qgc_plan
from skyplan.missions.model import Mission

EXTENSIONS = {"dji-wpml": ".kmz", "qgc-plan": ".plan", "mavlink-wpl": ".waypoints",
              "litchi-csv": ".csv", "kml": ".kml", "geojson": ".geojson"}
READERS = {"dji-wpml": dji_wpml.read, "qgc-plan": qgc_plan.read,
           "mavlink-wpl": mavlink_wpl.read, "litchi-csv": litchi_csv.read, "kml": kml.read,
           "geojson": geojson.read}
_BY_EXT = {v: k for k, v in EXTENSIONS.items()} | {".txt": None, ".json": None}


def sniff_format(path: Path) -> str:
    """Format name of a mission file, from its extension or else its first bytes."""
    path = Path(path)
    fmt = _BY_EXT.get(path.suffix.lower())
    if fmt:
        return fmt
    if zipfile.is_zipfile(path):
        return "dji-wpml"
    try:
        head = path.read_bytes()[:4096].decode("utf-8", "replace").lstrip("\ufeff \n\r\t")
    except OSError as err:
        raise InputError(f"cannot read ({err.strerror})", str(path), "check the path") from err
    if head.startswith("QGC WPL"):
        return "mavlink-wpl"
    if head.startswith("latitude,longitude"):
        return "litchi-csv"
    if head.startswith("<?xml") or head.startswith("<kml"):
        return "kml"
    if head.startswith("{"):
        return "qgc-plan" if '"fileType"' in head else "geojson"
    raise InputError("unknown mission format", str(path),
                     "skyplan reads .kmz, .plan, .waypoints, .csv (Litchi), .kml, .geojson")


def read_mission(path: str | Path) -> list[Mission]:
    """Read any exported mission file back (a fleet overview gives several missions)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such mission file", str(path), "check the path")
    with parsing("mission file", str(path), "re-export the mission"):
        return READERS[sniff_format(path)](path)


__all__ = ["EXTENSIONS", "READERS", "read_mission", "sniff_format", "Mission"]
