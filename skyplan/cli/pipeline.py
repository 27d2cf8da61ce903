"""Chain commands: `run`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option
from skyplan.ui import emit, info

ORDER = 90


def register(app: typer.Typer) -> None:
    @app.command()
    def run(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        start: str = typer.Option(None, "--from", help="first step to consider"),
        stop: str = typer.Option(None, "--to", help="last step to consider"),
        force: bool = typer.Option(False, "--force", help="rerun even fresh steps"),
        as_json: bool = json_option(),
    ) -> None:
        """Run the chain's steps in order, skipping those that are fresh."""
        from skyplan.pipeline import run_chain
        from skyplan.workspace import Workspace

        rep = run_chain(Workspace(workspace), start, stop, force,
                        on_step=lambda name: info(f"[bold]▶ {name}[/bold]"))
        emit(rep, as_json)
        ran = ", ".join(f"{n} ({rep.seconds[n]:.1f} s)" for n in rep.ran) or "nothing"
        info(f"ran: {ran}; fresh or skipped: {', '.join(rep.skipped) or 'none'}")
