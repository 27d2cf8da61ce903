"""Site commands: `blocks`, `gather`, `schedule` (paper §4)."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info

ORDER = 80


def register(app: typer.Typer) -> None:
    @app.command()
    def blocks(workspace: Path = typer.Argument(..., help="site workspace folder")) -> None:
        """Cut the site into blocks that each fit one flight; one workspace per block."""
        from skyplan.steps import blocks as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        res = step.run(ws, ws.load_config())
        bl = res.blocks.blocks
        tight = [b.id for b in bl if not b.fits]
        info(f"{len(bl)} blocks ({len(res.written)} written, {len(res.kept)} unchanged) of "
             f"{res.blocks.site['buildings']} buildings; longest estimated flight "
             f"{max(max(b.stage1_s, b.stage2_s) for b in bl) / 60:.1f} min of "
             f"{res.blocks.usable_endurance_s / 60:.1f}"
             + (f"; over endurance: {', '.join(tight)}" if tight else ""))
