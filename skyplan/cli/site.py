"""Site commands: `blocks`, `gather`, `schedule` (paper §4)."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 80


def register(app: typer.Typer) -> None:
    @app.command()
    def blocks(workspace: Path = typer.Argument(..., help="site workspace folder"),
               as_json: bool = json_option()) -> None:
        """Cut the site into blocks that each fit one flight; one workspace per block."""
        res, _ = run_step("blocks", workspace, as_json)
        bl = res.blocks.blocks
        tight = [b.id for b in bl if not b.fits]
        info(f"{len(bl)} blocks ({len(res.written)} written, {len(res.kept)} unchanged) of "
             f"{res.blocks.site['buildings']} buildings; longest estimated flight "
             f"{max(max(b.stage1_s, b.stage2_s) for b in bl) / 60:.1f} min of "
             f"{res.blocks.usable_endurance_s / 60:.1f}"
             + (f"; over endurance: {', '.join(tight)}" if tight else ""))

    @app.command()
    def schedule(
        workspace: Path = typer.Argument(..., help="site workspace folder (after `blocks`)"),
        drones: int = typer.Option(None, "--drones", "-n",
                                   help="force N capture drones (default: chosen automatically)"),
        as_json: bool = json_option(),
    ) -> None:
        """Three-stage pipeline timeline (eq. 11), auto-chosen N, Gantt and T_total(N) plots."""
        res, ws = run_step("schedule", workspace, as_json, n=drones)
        t1 = res.curve[0][1]
        info(f"N = {res.n} capture drones: T_total {res.t_total_s / 60:.1f} min "
             f"({res.t_total_s / t1:.0%} of N = 1; eq. 11: {res.t_eq11_s / 60:.1f} min); "
             f"wrote {ws.schedule.name}, {ws.schedule_gantt.name}, {ws.schedule_curve.name}")

    @app.command()
    def gather(workspace: Path = typer.Argument(..., help="site workspace folder"),
               as_json: bool = json_option()) -> None:
        """Site result from the planned blocks: viewpoints, routes and missions, overlaps once."""
        res, ws = run_step("gather", workspace, as_json)
        info(f"{res.blocks} blocks: {res.viewpoints} viewpoints ({res.planned - res.viewpoints} "
             f"overlap duplicates left out), {res.photos} photos in {ws.missions_dir}")
