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
        blocks: bool = typer.Option(False, "--blocks",
                                    help="run every block of a site (after `skyplan blocks`) "
                                    "as tasks on Dask, then gather the site result"),
        workers: int = typer.Option(None, "--workers", min=1,
                                    help="with --blocks: local Dask cluster of N worker "
                                    "processes (default 1)"),
        scheduler: str = typer.Option(None, "--scheduler",
                                      help="with --blocks: address of a running Dask "
                                      "scheduler, tcp://HOST:PORT"),
        only: str = typer.Option(None, "--only",
                                 help="with --blocks: only these blocks (comma-separated ids); "
                                 "the site result is not gathered"),
    ) -> None:
        """Run the chain's steps in order, skipping those that are fresh."""
        from skyplan.pipeline import run_chain
        from skyplan.workspace import Workspace

        if blocks:
            from skyplan.site_run import run_site

            ids = [b.strip() for b in only.split(",") if b.strip()] if only else None
            rep = run_site(Workspace(workspace), start, stop, workers, scheduler, force, ids)
            info(f"{len(rep.done)} of {rep.blocks} blocks done in {rep.seconds:.1f} s"
                 + ("; site result gathered" if rep.gathered else ""))
            return
        if workers is not None or scheduler is not None or only is not None:
            from skyplan.errors import InputError

            raise InputError("--workers, --scheduler and --only need --blocks", "skyplan run",
                             "add --blocks (a site cut with `skyplan blocks`)")

        rep = run_chain(Workspace(workspace), start, stop, force,
                        on_step=lambda name: info(f"[bold]▶ {name}[/bold]"))
        emit(rep, as_json)
        ran = ", ".join(f"{n} ({rep.seconds[n]:.1f} s)" for n in rep.ran) or "nothing"
        info(f"ran: {ran}; fresh or skipped: {', '.join(rep.skipped) or 'none'}")
