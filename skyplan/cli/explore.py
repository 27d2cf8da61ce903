"""`skyplan explore`: online multi-drone frontier exploration, a provider of the scan stage."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 21


def register(app: typer.Typer) -> None:
    @app.command()
    def explore(workspace: Path = typer.Argument(..., help="workspace with a ground-truth scene"),
                as_json: bool = json_option()) -> None:
        """Explore the unknown scene with the fleet (frontiers, OT task sharing) into scan/."""
        res, ws = run_step("explore", workspace, as_json)
        stops = ", ".join(f"{k}: {v}" for k, v in sorted(res.stops.items()))
        info(f"explore: {res.legs} legs, {res.senses} sensing positions, {res.frames} frames")
        info(f"flown {res.length_m:.0f} m in all, makespan {res.makespan_s / 60:.1f} min "
             f"({res.makespan_batteries:.2f} batteries); stopped ({stops})")
        info(f"observed surface {res.observed_surface_m2:.0f} m², unknown "
             f"{100 * res.unknown_fraction:.1f}% of the block -> {ws.exploration}")
