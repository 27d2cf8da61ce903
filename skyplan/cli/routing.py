"""Routing commands: `assign`, `route`, `validate`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 50



def register(app: typer.Typer) -> None:
    @app.command()
    def assign(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        drones: int = typer.Option(None, "--drones", "-n",
                                   help="use N drones: the first N of the fleet, or the fleet "
                                   "pattern repeated (clone k of A is A-k at A's airport); "
                                   "saved as routing.drones in WS/skyplan.yaml"),
        as_json: bool = json_option(),
    ) -> None:
        """Share the viewpoints among the drones (optimal mass transport, paper eq. 10)."""
        res, _ = run_step("assign", workspace, as_json, {"routing.drones": drones},
                          f"--drones {drones}")
        shares = ", ".join(f"{k}: {v}" for k, v in res.counts.items())
        info(f"assigned {res.n_viewpoints} viewpoints to {res.n_drones} drones ({res.method}): "
             f"{shares}; estimated makespan {res.makespan_s / 60:.1f} min")

    @app.command()
    def route(workspace: Path = typer.Argument(..., help="workspace folder"),
              as_json: bool = json_option()) -> None:
        """Collision-free tours per drone, split into battery sorties; validated before writing."""
        res, _ = run_step("route", workspace, as_json)
        info(f"routes: {res.n_drones} drones, {res.n_sorties} sorties, {res.n_waypoints} "
             f"waypoints ({res.n_transit} transit), {res.length_m:.0f} m, makespan "
             f"{res.makespan_s / 60:.1f} min; validation ok")

    @app.command()
    def validate(workspace: Path = typer.Argument(..., help="workspace folder"),
                 as_json: bool = json_option()) -> None:
        """Independent safety check of routes.json against the voxel map."""
        res, _ = run_step("validate", workspace, as_json)
        c = res.checked
        info(f"validation ok: {c['drones']} drones, {c['sorties']} sorties, {c['segments']} "
             f"segments, {c['viewpoints']} viewpoints")
