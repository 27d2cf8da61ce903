"""`skyplan demo`: the whole chain on a built-in scene, with the baselines beside it."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info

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
        max_photos: int = typer.Option(300, "--max-photos",
                                       help="photograph and reconstruct plans up to this size"),
    ) -> None:
        """Plan, fly (simulated), reconstruct and evaluate skyplan against baselines."""
        from skyplan.steps import demo as step

        patterns = tuple(p.strip() for p in baselines.split(",") if p.strip())
        res = step.run(folder, scene, patterns, config, max_photos)
        took = ", ".join(f"{k} {v:.0f} s" for k, v in res.seconds.items())
        info(f"demo done ({took}); table in {folder / 'comparison.md'}")
