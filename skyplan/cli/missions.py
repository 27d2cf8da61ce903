"""Mission commands: `export-missions`, `inspect`."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from skyplan.ui import console, info

ORDER = 60


def register(app: typer.Typer) -> None:
    @app.command("export-missions")
    def export_missions(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        formats: str = typer.Option(None, "--format", "-f",
                                    help="comma-separated: dji-wpml,qgc-plan,mavlink-wpl,"
                                         "litchi-csv,kml,geojson (default: export.formats)"),
        out: Path = typer.Option(None, "--out", "-o", help="output folder (default WS/missions)"),
    ) -> None:
        """Write flight files per drone and sortie (refused unless routes are validated)."""
        from skyplan.steps import export_missions as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        cfg = ws.load_config()
        res = step.run(ws, cfg, step.parse_formats(formats, cfg.export.formats), out)
        merged = {k: v for k, v in res.merged_photos.items() if v}
        info(f"{len(res.files)} mission files in {res.out_dir}: {res.n_waypoints} waypoints, "
             f"{res.n_photos} photos, one file per sortie"
             + (f"; photos merged onto co-located waypoints: {merged}" if merged else ""))
        info(f"flight card: {res.out_dir / 'flight-card.html'}")
        info(f"return-home height: {res.rth_height_m:.1f} m above take-off (DJI files carry it; "
             "set the autopilot's RTL altitude to at least this for MAVLink missions)")

    @app.command()
    def inspect(
        file: Path = typer.Argument(..., help="mission file (.kmz .plan .waypoints .csv .kml "
                                              ".geojson)"),
        as_json: bool = typer.Option(False, "--json", help="print JSON instead of a table"),
        speed: float = typer.Option(5.0, "--speed", min=0.1,
                                    help="speed (m/s) where the file gives none"),
        capture_s: float = typer.Option(2.0, "--capture-s", min=0.0,
                                        help="time per photo for the duration estimate"),
    ) -> None:
        """Summarise a mission file: drone, waypoints, photos, length, altitudes, duration."""
        from rich.table import Table

        from skyplan.missions import read_mission
        from skyplan.missions.summary import summarize

        rows = [summarize(m, speed, capture_s) for m in read_mission(file)]
        if as_json:
            typer.echo(json.dumps({"file": str(file), "missions": rows}, indent=1))
            return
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
