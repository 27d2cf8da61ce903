"""`skyplan report`: the plan as one self-contained HTML page (3D view, tables, plots)."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info

ORDER = 65


def register(app: typer.Typer) -> None:
    @app.command()
    def report(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        others: list[Path] = typer.Option(None, "--with", help="more workspaces for the "
                                                               "compare table"),
    ) -> None:
        """Write WS/report.html (mesh, frusta, routes, coverage, compare, plots) and plan.ply."""
        from skyplan.steps import report as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        res = step.run(ws, ws.load_config(), others or [])
        info(f"report: {res.path} ({res.n_triangles} triangles, {res.n_frusta} camera frusta, "
             f"{res.n_route_segments} route segments); frusta and routes: {res.ply}")
