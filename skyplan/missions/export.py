"""Writing a validated plan's mission files: every sortie in every format, the fleet
overview, the pilot's flight card and ``index.json``, in one atomic swap.

Used by `skyplan export-missions` (one workspace) and `skyplan gather` (one folder per block).
Where co-located waypoints were merged for an app's minimum spacing, the chords flown instead
are re-checked for clearance against ``WS/voxels/occupancy.npz``; everything is built in
memory first, so any refusal happens before a byte is written.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import SafetyError
from skyplan.formats.routes import Routes
from skyplan.missions import EXTENSIONS, FLYABLE, WRITERS, flight_card, geojson, kml
from skyplan.missions.geodesy import GeoFrame
from skyplan.missions.model import MissionPlan
from skyplan.missions.payloads import check_payload
from skyplan.missions.plan import build_plans, merged_segments
from skyplan.workspace import Workspace, atomic_dir, write_json, write_text


@dataclass
class ExportResult:
    out_dir: Path
    files: list[dict] = field(default_factory=list)
    n_waypoints: int = 0
    n_photos: int = 0
    merged_photos: dict[str, int] = field(default_factory=dict)
    rth_height_m: float = 0.0


class ClearanceTest:
    """Segments a, b -> bool per segment: keeps the safety distance from occupied or unknown
    space in ``WS/voxels/occupancy.npz`` (read on first use)."""

    def __init__(self, ws: Workspace, cfg: SkyplanConfig):
        self.path, self.cfg, self._vm = ws.occupancy, cfg, None

    def clearance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if self._vm is None:
            from skyplan.formats.voxels import read_voxel_map

            self._vm = read_voxel_map(self.path)
        step = self.cfg.routing.check_step_m or 0.25 * self._vm.voxel_size
        return self._vm.segment_clearance(a, b, step)

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self.clearance(a, b) >= self.cfg.drone.safety_distance_m - 1e-3


def check_merged_clearance(ws: Workspace, cfg: SkyplanConfig, routes: Routes,
                           plans: dict[str, list[MissionPlan]],
                           clear: ClearanceTest | None) -> None:
    """Refuse (SafetyError) when a chord flown instead of merged waypoints comes closer to
    occupied or unknown space than the safety distance (or cannot be checked)."""
    by_key = {(d.id, k + 1): s for d in routes.drones for k, s in enumerate(d.sorties)}
    a, b, where = [], [], []
    for fmt, ps in plans.items():
        for p in ps:
            sa, sb = merged_segments(p, by_key[(p.drone, p.sortie)])
            a.append(sa)
            b.append(sb)
            where += [f"{fmt} {p.name}"] * len(sa)
    if not where:
        return
    if clear is None:
        raise SafetyError(f"merged waypoints change {len(where)} segment(s) of the validated "
                          "routes and there is no occupancy map to re-check them",
                          str(ws.occupancy), "run `skyplan fuse` (or export only formats "
                          "without a minimum spacing)")
    cl = clear.clearance(np.concatenate(a), np.concatenate(b))
    safety = cfg.drone.safety_distance_m
    if cl.size and cl.min() < safety - 1e-3:
        i = int(cl.argmin())
        raise SafetyError(f"{where[i]}: the segment flown instead of merged waypoints keeps "
                          f"{cl[i]:.3f} m from obstacles, below the safety distance {safety} m",
                          str(ws.routes), "lower the format's minimum spacing if the app "
                          "allows it, or drop the format")


def heights_note(frame: GeoFrame, cfg: SkyplanConfig) -> str:
    """What datum the files' heights are in (index.json, flight card)."""
    rel = ("waypoint heights relative to the take-off point" if cfg.export.height_mode ==
           "relative" else "absolute waypoint heights (DJI WGS84 ellipsoid, MAVLink/KML AMSL)")
    n = frame.undulation_m
    home = (f"home/KML heights AMSL (EGM96 undulation {n:g} m)" if n is not None else
            "AMSL" if frame.ref == "amsl" else
            "home/KML heights ellipsoidal: no geoid model, AMSL unknown")
    return f"{rel}; {home}"


def _write_card(out: Path, plans: dict[str, list[MissionPlan]], routes: Routes,
                cfg: SkyplanConfig, files: list[dict], title: str) -> None:
    fly = {f: ps for f, ps in plans.items() if f in FLYABLE} or plans
    names = {(r["format"], Path(r["path"]).stem): r["path"] for r in files if r["drone"]}
    blocks = flight_card.card_blocks(fly, routes, cfg, names, title,
                                     heights_note(fly[next(iter(fly))][0].frame, cfg))
    write_text(Workspace.flight_card(out, ".md"), flight_card.to_markdown(blocks))
    write_text(Workspace.flight_card(out, ".html"), flight_card.to_html(blocks))


def write_missions(ws: Workspace, routes: Routes, raw: bytes, cfg: SkyplanConfig,
                   formats: list[str], out_dir: Path) -> ExportResult:
    """Write every sortie of ``routes`` (validated, from the bytes ``raw``, planned in ``ws``)
    into ``out_dir`` in one atomic swap, with its ``index.json``."""
    frame = GeoFrame(cfg.geo, cfg.export.geoid_undulation_m)
    # build everything in memory first: any refusal happens before a byte is written
    check_payload(cfg)
    clear = ClearanceTest(ws, cfg) if ws.occupancy.exists() else None
    plans = {fmt: build_plans(routes, cfg, fmt, frame, clear) for fmt in formats}
    check_merged_clearance(ws, cfg, routes, plans, clear)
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
                last = plan.points[-1]
                res.files.append({
                    "path": str(path.relative_to(tmp)), "format": fmt, "drone": plan.drone,
                    "sortie": plan.sortie, "n_sorties": plan.n_sorties,
                    "waypoints": len(plan.points), "photos": plan.n_photos,
                    "merged_photos": sum(len(p.shots) - 1 for p in plan.points if p.shots),
                    "max_photo_shift_m": round(max((s.offset_m for p in plan.points
                                                    for s in p.shots), default=0.0), 4),
                    "route_waypoints": [plan.points[0].route_index,
                                        last.route_last if last.route_last >= 0
                                        else last.route_index]})
            res.merged_photos[fmt] = sum(len(p.shots) - 1 for pl in plans[fmt]
                                         for p in pl.points if p.shots)
        # the fleet overview (every drone and sortie, unsplit) is always written
        overview = plans.get("kml") or build_plans(routes, cfg, "kml", frame)
        kml.write(overview, Workspace.fleet_file(tmp, ".kml"), "skyplan fleet overview")
        geojson.write(overview, Workspace.fleet_file(tmp, ".geojson"))
        res.files += [{"path": "fleet.kml", "format": "kml", "drone": None},
                      {"path": "fleet.geojson", "format": "geojson", "drone": None}]
        res.rth_height_m = max(p.rth_height_rel for p in overview)
        first = plans[formats[0]] if formats else []
        res.n_waypoints = sum(len(p.points) for p in first)
        res.n_photos = sum(p.n_photos for p in first)
        _write_card(tmp, plans, routes, cfg, res.files, ws.root.resolve().name)
        res.files += [{"path": Workspace.flight_card(Path("."), ext).name, "format": "card",
                       "drone": None} for ext in (".md", ".html")]
        write_json(Workspace.missions_index(tmp), {
            "format": "skyplan-missions", "version": 1,
            "routes_sha256": hashlib.sha256(raw).hexdigest(),
            "height_mode": cfg.export.height_mode, "formats": formats,
            "heights": heights_note(frame, cfg),
            "rth_height_m": round(res.rth_height_m, 2),
            "waypoints": res.n_waypoints, "photos": res.n_photos, "files": res.files})
    return res
