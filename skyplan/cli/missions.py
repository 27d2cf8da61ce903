"""Mission commands: `export-missions`, `inspect`."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from skyplan.cli.common import json_option
from skyplan.ui import console, emit, info

ORDER = 60


def register(app: typer.Typer) -> None:
    @app.command("export-missions")
    def export_missions(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        formats: str = typer.Option(None, "--format", "-f",
                                    help="comma-separated: dji-wpml,qgc-plan,mavlink-wpl,"
                                         "litchi-csv,kml,geojson (default: export.formats; "
                                         "saved there unless --out is given)"),
        out: Path = typer.Option(None, "--out", "-o", help="output folder (default WS/missions)"),
        as_json: bool = json_option(),
    ) -> None:
        """Write flight files per drone and sortie (refused unless routes are validated)."""
        from skyplan.pipeline import execute
        from skyplan.steps import export_missions as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        cfg = ws.load_config()
        chosen = step.parse_formats(formats, cfg.export.formats)
        if out is None:  # into the workspace: saved, so `skyplan run` keeps the choice
            cfg = ws.override_config({"export.formats": chosen if formats else None},
                                     f"--format {formats}")
        res = execute("export-missions", ws, cfg, keep_log=True, formats=chosen, out=out)
        emit(res, as_json)
        merged = ", ".join(f"{k} {v}" for k, v in res.merged_photos.items() if v)
        info(f"{len(res.files)} mission files in {res.out_dir}: {res.n_waypoints} waypoints, "
             f"{res.n_photos} photos, one file per sortie"
             + (f"; photos merged onto co-located waypoints: {merged}" if merged else ""))
        info(f"flight card: {ws.flight_card(res.out_dir, '.html')}")
        info(f"return-home height: {res.rth_height_m:.1f} m above take-off (DJI files carry it; "
             "set the autopilot's RTL altitude to at least this for MAVLink missions)")

    @app.command()
    def inspect(
        files: list[Path] = typer.Argument(..., help="mission file(s) (.kmz .plan .waypoints "
                                                     ".csv .kml .geojson)"),
        as_json: bool = typer.Option(False, "--json", help="print JSON instead of a table"),
        speed: float = typer.Option(5.0, "--speed", min=0.1,
                                    help="speed (m/s) where the file gives none"),
        capture_s: float = typer.Option(2.0, "--capture-s", min=0.0,
                                        help="time per photo for the duration estimate"),
    ) -> None:
        """Summarise mission files: drone, waypoints, photos, length, altitudes, duration."""
        from skyplan.missions import read_mission
        from skyplan.missions.summary import summarize

        per_file = [(f, [summarize(m, speed, capture_s) for m in read_mission(f)]) for f in files]
        if as_json:
            out = [{"file": str(f), "missions": rows} for f, rows in per_file]
            typer.echo(json.dumps(out[0] if len(out) == 1 else out, indent=1))
            return
        for file, rows in per_file:
            _table(file, rows)

    def _table(file: Path, rows: list[dict]) -> None:
        from rich.table import Table

        table = Table(title=str(file))
        for title in ("drone", "sortie", "wps", "photos", "length m", "alt m", "ref", "end",
                      "time"):
            table.add_column(title, justify="right" if title in ("wps", "photos", "length m")
                             else "left")
        for r in rows:
            dur = int(round(r["duration_s"]))
            table.add_row(str(r["drone"] or ""), r["sortie_short"], str(r["waypoints"]),
                          str(r["photos"]), f"{r['length_m']:.1f}",
                          "" if r["min_alt_m"] is None else
                          f"{r['min_alt_m']:.1f}..{r['max_alt_m']:.1f}", r["height_ref"],
                          str(r["finish"] or ""), f"{dur // 60}:{dur % 60:02d}")
        console.print(table)
