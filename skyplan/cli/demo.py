"""`skyplan demo`: the whole chain on a built-in scene, with the baselines beside it."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option
from skyplan.ui import emit, info

ORDER = 95


def register(app: typer.Typer) -> None:
    @app.command()
    def demo(
        folder: Path = typer.Argument(Path("work/demo"), help="folder for the demo workspaces"),
        scene: str = typer.Option("pavilion", "--scene", help="built-in scene or mesh path"),
        baselines: str = typer.Option("lawnmower,oblique", "--baselines",
                                      help="comma-separated baseline patterns ('' for none)"),
        config: Path = typer.Option(None, "--config", "-c",
                                    help="YAML config (default: skyplan/presets/demo.yaml)"),
        max_photos: int = typer.Option(450, "--max-photos",
                                       help="photograph and reconstruct plans up to this size"),
        as_json: bool = json_option(),
    ) -> None:
        """Plan, fly (simulated), reconstruct and evaluate skyplan against baselines."""
        from skyplan import demo as step

        patterns = tuple(p.strip() for p in baselines.split(",") if p.strip())
        res = step.run(folder, scene, patterns, config, max_photos)
        emit(res, as_json)
        took = ", ".join(f"{k} {v:.0f} s" for k, v in res.seconds.items())
        if res.failed:
            first = res.errors[0]
            what = "; ".join(f"{k} at {v}" for k, v in res.failed.items())
            raise type(first)(f"{len(res.failed)} of {len(res.seconds)} plans failed ({what})",
                              "demo", f"table in {folder / 'comparison.md'}")
        info(f"demo done ({took}); table in {folder / 'comparison.md'}")
