"""Workspace commands: `init`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option
from skyplan.ui import emit, info

ORDER = 10


def register(app: typer.Typer) -> None:
    @app.command()
    def init(
        workspace: Path = typer.Argument(..., help="workspace folder to create"),
        config: Path = typer.Option(None, "--config", "-c",
                                    help="YAML config file or preset name (demo, default)"),
        force: bool = typer.Option(False, "--force", help="overwrite an existing configuration"),
        scene: str = typer.Option(None, "--scene", "-s",
                                  help="ground truth: pavilion, complex, sculpture, district, "
                                       "a mesh file or a CityJSON model"),
        crs: str = typer.Option(None, "--crs", help="the mesh's projected CRS (EPSG:XXXX): "
                                                    "missions at its true position"),
        origin: str = typer.Option(None, "--origin", help="LAT,LON,ALT of a local mesh's origin"),
        heights: str = typer.Option("amsl", "--heights",
                                    help="what the mesh's z (or ALT) is: amsl or ellipsoid"),
        as_json: bool = json_option(),
    ) -> None:
        """Create a workspace with its resolved configuration (and a ground-truth scene)."""
        from skyplan.logs import step_log
        from skyplan.steps import init as step
        from skyplan.workspace import Workspace

        with step_log(Workspace(workspace), "init", keep=True):
            res = step.run(workspace, config, force=force, scene=scene, crs=crs, origin=origin,
                           heights=heights)
        emit({"workspace": res.workspace, "scene": res.scene, "n_triangles": res.n_triangles},
             as_json)
        if res.scene:
            info(f"scene '{res.scene}' installed ({res.n_triangles} triangles)")
        g = res.config.geo
        if crs or origin or (res.georef or {}).get("kind") == "projected":
            n = res.config.export.geoid_undulation_m
            info(f"site origin {g.lat_deg:.7f}, {g.lon_deg:.7f}, {g.height_m:.3f} m "
                 f"({g.height_ref}); geoid undulation "
                 + (f"{n:.3f} m (EGM96)" if n is not None else "unknown (no offline EGM96 grid)"))
        info(f"workspace ready: {res.workspace}")
        if res.site:
            from skyplan.sites import BLOCKS_HINT

            info(f"note: this scene is too big for one workspace (scan and fuse will refuse "
                 f"it); {BLOCKS_HINT}")
