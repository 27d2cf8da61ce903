"""Viewpoint commands: `viewpoints` and `coverage`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info

ORDER = 40



def register(app: typer.Typer) -> None:
    @app.command()
    def viewpoints(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        method: str = typer.Option(None, "--method",
                                   help="tangent (paper §3.2) or normal (TSDF gradient); saved "
                                   "as planning.method in WS/skyplan.yaml"),
    ) -> None:
        """Best-coverage viewpoints from the fused voxel map -> WS/viewpoints.json (+ .csv)."""
        from skyplan.steps import viewpoints as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        step.run(ws, ws.override_config({"planning.method": method}, f"--method {method}"))
        info(f"wrote {ws.viewpoints} and {ws.viewpoints_csv}")

    @app.command()
    def coverage(
        workspace: Path = typer.Argument(..., help="workspace folder"),
    ) -> None:
        """Coverage and reconstructability of WS/viewpoints.json -> WS/coverage/."""
        from skyplan.steps import coverage as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        res = step.run(ws)
        for name, s in res.report["surfaces"].items():
            info(f"{name}: {s['area_m2']:.1f} m², ≥1 view {s['frac_ge1']:.1%}, "
                 f"≥{s['k']} views {s['frac_ge3']:.1%}, h ≥ 3 {s['frac_h_ge3']:.1%}")
        info(f"wrote {ws.coverage_dir}/report.json")
