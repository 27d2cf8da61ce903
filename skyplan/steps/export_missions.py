"""`skyplan export-missions`: routes.json -> flight files for real drones, one per battery sortie.

Refuses (SafetyError, nothing written) unless ``validation.json`` says ok and nothing it
depended on (routes, occupancy map, scan, scene, safety config sections) has changed since
(:func:`skyplan.verdict.require_validated`), and refuses any waypoint above
``drone.max_altitude_m``. Where co-located waypoints were merged for an app's minimum spacing,
the chords flown instead are re-checked for clearance against ``WS/voxels/occupancy.npz``; a
file its app would reject is refused (InfeasibleError). Writes the pilot's flight card
(``flight-card.md`` / ``.html``) beside the files. The whole output folder is written to a
temporary folder and swapped in at the end, so a failed export leaves the previous one untouched.
"""

from __future__ import annotations

import time
from pathlib import Path

from skyplan.config import SkyplanConfig
from skyplan.config.export import ALL_FORMATS
from skyplan.errors import InputError
from skyplan.missions.export import ExportResult, write_missions
from skyplan.missions.plan import check_altitudes
from skyplan.pipeline import record
from skyplan.verdict import require_validated
from skyplan.workspace import Workspace

STEP = "export-missions"


def parse_formats(text: str | None, default: list[str]) -> list[str]:
    """'dji-wpml,kml' -> ['dji-wpml', 'kml'] (checked); None -> the configured formats."""
    if text is None:
        return list(default)
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in ALL_FORMATS]
    if bad or not names:
        raise InputError(f"unknown mission format(s) {bad or '(none)'}", "--format",
                         f"use a comma-separated list of {', '.join(ALL_FORMATS)}")
    return list(dict.fromkeys(names))


def _guard_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or (any(out.iterdir())
                                              and not Workspace.missions_index(out).exists())):
        raise InputError("output folder exists and is not a skyplan mission export",
                         str(out), "choose an empty or new folder for --out")


def run(ws: Workspace, cfg: SkyplanConfig, formats: list[str] | None = None,
        out: str | Path | None = None) -> ExportResult:
    """Export every sortie of every drone in each format; returns what was written."""
    started = time.time()
    formats = list(formats) if formats is not None else list(cfg.export.formats)
    routes, raw = ws.load_routes_bytes()
    require_validated(ws, cfg)  # the gate: verdict ok, and nothing it depended on changed
    check_altitudes(routes, cfg)
    if not routes.drones or not any(d.sorties for d in routes.drones):
        raise InputError("routes.json has no sortie", str(ws.routes), "rerun `skyplan route`")
    out_dir = Path(out) if out is not None else ws.missions_dir
    _guard_out(out_dir)
    res = write_missions(ws, routes, raw, cfg, formats, out_dir)
    inside = out_dir.resolve().is_relative_to(ws.root.resolve())
    outputs = [ws.root / out_dir.resolve().relative_to(ws.root.resolve())] if inside else []
    record(ws, STEP, cfg, started, outputs=outputs,
           extra=None if inside else {"out_dir": str(out_dir)})
    return res


