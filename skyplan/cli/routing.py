"""Routing commands: `assign`, `route`, `validate`."""

from __future__ import annotations

from pathlib import Path

import typer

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
    ) -> None:
        """Share the viewpoints among the drones (optimal mass transport, paper eq. 10)."""
        from skyplan.steps import assign as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        cfg = ws.override_config({"routing.drones": drones}, f"--drones {drones}")
        res = step.run(ws, cfg)
        shares = ", ".join(f"{k}: {v}" for k, v in res.counts.items())
        info(f"assigned {res.n_viewpoints} viewpoints to {res.n_drones} drones ({res.method}): "
             f"{shares}; estimated makespan {res.makespan_s / 60:.1f} min")

    @app.command()
    def route(workspace: Path = typer.Argument(..., help="workspace folder")) -> None:
        """Collision-free tours per drone, split into battery sorties; validated before writing."""
        from skyplan.steps import route as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        res = step.run(ws, ws.load_config())
        info(f"routes: {res.n_drones} drones, {res.n_sorties} sorties, {res.n_waypoints} "
             f"waypoints ({res.n_transit} transit), {res.length_m:.0f} m, makespan "
             f"{res.makespan_s / 60:.1f} min; validation ok")

    @app.command()
    def validate(workspace: Path = typer.Argument(..., help="workspace folder")) -> None:
        """Independent safety check of routes.json against the voxel map."""
        from skyplan.steps import validate as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        res = step.run(ws, ws.load_config())
        c = res.checked
        info(f"validation ok: {c['drones']} drones, {c['sorties']} sorties, {c['segments']} "
             f"segments, {c['viewpoints']} viewpoints")
