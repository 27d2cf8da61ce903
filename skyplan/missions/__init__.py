"""Mission files for real drones: one writer and one matched reader per format, and geodesy.

Formats (``export.formats`` names): ``dji-wpml`` (.kmz), ``qgc-plan`` (.plan), ``mavlink-wpl``
(.waypoints), ``litchi-csv`` (.csv), ``kml`` (.kml) and ``geojson`` (.geojson) previews.
``read_mission(path)`` reads any of them back (by extension, else by content).
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from skyplan.errors import InputError
from skyplan.formats.fields import parsing
from skyplan.missions import dji_wpml, geojson, kml, litchi_csv, mavlink_wpl, qgc_plan
from skyplan.missions.model import Mission


@dataclass(frozen=True)
class MissionFormat:
    """One mission format: file extension, reader, and the per-sortie flight-file writer
    (``None`` for the KML/GeoJSON previews, which the export writes per drone and fleet)."""

    ext: str
    read: Callable[[Path], list[Mission]]
    write: Callable | None = None


#: The one registry of mission formats (``export.formats`` names), flyable ones first.
FORMATS: dict[str, MissionFormat] = {
    "dji-wpml": MissionFormat(".kmz", dji_wpml.read, dji_wpml.write),
    "litchi-csv": MissionFormat(".csv", litchi_csv.read, litchi_csv.write),
    "qgc-plan": MissionFormat(".plan", qgc_plan.read, qgc_plan.write),
    "mavlink-wpl": MissionFormat(".waypoints", mavlink_wpl.read, mavlink_wpl.write),
    "kml": MissionFormat(".kml", kml.read),
    "geojson": MissionFormat(".geojson", geojson.read),
}
EXTENSIONS = {k: f.ext for k, f in FORMATS.items()}
READERS = {k: f.read for k, f in FORMATS.items()}
WRITERS = {k: f.write for k, f in FORMATS.items() if f.write is not None}
FLYABLE = tuple(WRITERS)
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


__all__ = ["EXTENSIONS", "FLYABLE", "FORMATS", "READERS", "WRITERS", "MissionFormat",
           "read_mission", "sniff_format", "Mission"]
