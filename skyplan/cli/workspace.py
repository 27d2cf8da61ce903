"""Workspace commands: `init`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info

ORDER = 10


def register(app: typer.Typer) -> None:
    @app.command()
    def init(
        workspace: Path = typer.Argument(..., help="workspace folder to create"),
        config: Path = typer.Option(None, "--config", "-c", help="YAML config (default: built-in)"),
        force: bool = typer.Option(False, "--force", help="overwrite an existing configuration"),
        scene: str = typer.Option(None, "--scene", "-s",
                                  help="ground truth: pavilion, complex, sculpture, district "
                                  "or a mesh file"),
    ) -> None:
        """Create a workspace with its resolved configuration (and a ground-truth scene)."""
        from skyplan.steps import init as step

        res = step.run(workspace, config, force=force, scene=scene)
        if res.scene:
            info(f"scene '{res.scene}' installed ({res.n_triangles} triangles)")
        info(f"workspace ready: {res.workspace}")
        if res.site:
            from skyplan.sites import BLOCKS_HINT

            info(f"note: this scene is too big for one workspace (scan and fuse will refuse "
                 f"it); {BLOCKS_HINT}")
