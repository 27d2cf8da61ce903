"""Workspace commands: `init`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info


def register(app: typer.Typer) -> None:
    @app.command()
    def init(
        workspace: Path = typer.Argument(..., help="workspace folder to create"),
        config: Path = typer.Option(None, "--config", "-c", help="YAML config (default: built-in)"),
        force: bool = typer.Option(False, "--force", help="overwrite an existing configuration"),
    ) -> None:
        """Create a workspace with its resolved configuration."""
        from skyplan.steps import init as step

        res = step.run(workspace, config, force=force)
        info(f"workspace ready: {res.workspace}")
