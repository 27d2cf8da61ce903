"""`skyplan export-missions`: routes.json -> flight files for real drones, per drone and sortie.

Refuses (SafetyError, nothing written) unless ``validation.json`` says ok for the current
routes.json bytes, and refuses any waypoint above ``drone.max_altitude_m``. The whole output
folder is written to a temporary folder and swapped in at the end, so a failed export leaves
the previous one untouched.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path

from skyplan.config import SkyplanConfig
from skyplan.config.export import ALL_FORMATS
from skyplan.errors import InputError, SafetyError
from skyplan.formats.routes import Routes, routes_from_dict
from skyplan.missions import EXTENSIONS, dji_wpml, geojson, kml, litchi_csv, mavlink_wpl, qgc_plan
from skyplan.missions.geodesy import GeoFrame
from skyplan.missions.plan import build_plans, check_altitudes
from skyplan.pipeline import record
from skyplan.workspace import Workspace, atomic_dir, read_json, write_json

STEP = "export-missions"
WRITERS = {"dji-wpml": dji_wpml.write, "qgc-plan": qgc_plan.write,
           "mavlink-wpl": mavlink_wpl.write, "litchi-csv": litchi_csv.write}


@dataclass
class ExportResult:
    out_dir: Path
    files: list[dict] = field(default_factory=list)
    n_waypoints: int = 0
    n_photos: int = 0
    split_sorties: dict[str, int] = field(default_factory=dict)
    rth_height_m: float = 0.0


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


def check_validation(ws: Workspace, routes_bytes: bytes) -> None:
    """Refuse unless validation.json is ok and was made from these exact routes.json bytes."""
    fix = "run `skyplan validate WS` (after `skyplan route`) first"
    if not ws.validation.exists():
        raise SafetyError("routes have not been validated (no validation.json)",
                          str(ws.validation), fix)
    try:
        val = read_json(ws.validation, "validation file")
        ok, digest = val["ok"], val["routes_sha256"]
    except (InputError, KeyError, TypeError) as err:
        raise SafetyError(f"unreadable validation ({err})", str(ws.validation), fix) from err
    if ok is not True:
        viol = val.get("violations") or []
        first = ""
        if viol and isinstance(viol[0], dict):
            v = viol[0]
            first = (f" (first: {v.get('kind')} drone {v.get('drone')} sortie {v.get('sortie')}"
                     f": {v.get('detail')})")
        raise SafetyError(f"routes failed validation with {len(viol)} violation(s){first}",
                          str(ws.validation), "fix the plan, rerun `skyplan route` and "
                          "`skyplan validate`")
    if digest != hashlib.sha256(routes_bytes).hexdigest():
        raise SafetyError("validation is stale: routes.json changed after it was validated",
                          str(ws.validation), "rerun `skyplan validate WS`")


def _load_routes(ws: Workspace) -> tuple[Routes, bytes]:
    if not ws.routes.exists():
        raise InputError("missing routes file", str(ws.routes), "run `skyplan route` first")
    raw = ws.routes.read_bytes()
    return routes_from_dict(read_json(ws.routes, "routes file"), str(ws.routes)), raw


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
    routes, raw = _load_routes(ws)
    check_validation(ws, raw)
    check_altitudes(routes, cfg)
    if not routes.drones or not any(d.sorties for d in routes.drones):
        raise InputError("routes.json has no sortie", str(ws.routes), "rerun `skyplan route`")
    frame = GeoFrame(cfg.geo, cfg.export.geoid_undulation_m)
    out_dir = Path(out) if out is not None else ws.missions_dir
    _guard_out(out_dir)

    # build everything in memory first: any refusal happens before a byte is written
    plans = {fmt: build_plans(routes, cfg, fmt, frame) for fmt in formats}
    res = ExportResult(out_dir=out_dir)
    with atomic_dir(out_dir) as tmp:
        for fmt in formats:
            ext = EXTENSIONS[fmt]
            for plan in plans[fmt]:
                path = Workspace.mission_file(tmp, fmt, plan.name, ext)
                path.parent.mkdir(parents=True, exist_ok=True)
                if fmt == "kml":
                    kml.write([plan], path, plan.title)
                elif fmt == "geojson":
                    geojson.write([plan], path)
                else:
                    WRITERS[fmt](plan, cfg.export, path)
                res.files.append({
                    "path": str(path.relative_to(tmp)), "format": fmt, "drone": plan.drone,
                    "sortie": plan.sortie, "n_sorties": plan.n_sorties, "part": plan.part,
                    "n_parts": plan.n_parts, "waypoints": len(plan.points),
                    "photos": sum(p.photo for p in plan.points),
                    "route_waypoints": [plan.points[0].route_index,
                                        plan.points[-1].route_index]})
            res.split_sorties[fmt] = sum(1 for p in plans[fmt] if p.part == 2)
        # the fleet overview (every drone and sortie, unsplit) is always written
        overview = plans.get("kml") or build_plans(routes, cfg, "kml", frame)
        kml.write(overview, Workspace.fleet_file(tmp, ".kml"), "skyplan fleet overview")
        geojson.write(overview, Workspace.fleet_file(tmp, ".geojson"))
        res.files += [{"path": "fleet.kml", "format": "kml", "drone": None},
                      {"path": "fleet.geojson", "format": "geojson", "drone": None}]
        res.rth_height_m = max(p.rth_height_rel for p in overview)
        first = plans[formats[0]] if formats else []
        res.n_waypoints = sum(len(p.points) for p in first)
        res.n_photos = sum(sum(q.photo for q in p.points) for p in first)
        write_json(Workspace.missions_index(tmp), {
            "format": "skyplan-missions", "version": 1,
            "routes_sha256": hashlib.sha256(raw).hexdigest(),
            "height_mode": cfg.export.height_mode, "formats": formats,
            "rth_height_m": round(res.rth_height_m, 2),
            "waypoints": res.n_waypoints, "photos": res.n_photos, "files": res.files})
    inside = out_dir.resolve().is_relative_to(ws.root.resolve())
    outputs = [ws.root / out_dir.resolve().relative_to(ws.root.resolve())] if inside else []
    record(ws, STEP, cfg, started, outputs=outputs,
           extra=None if inside else {"out_dir": str(out_dir)})
    return res
