"""Depth commands: `scan` (simulated scanning ball) and `import-depth` (real sequences)."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 20


def register(app: typer.Typer) -> None:
    @app.command()
    def scan(workspace: Path = typer.Argument(..., help="workspace with a ground-truth scene"),
             as_json: bool = json_option()) -> None:
        """Fly the simulated scanning ball around the scene and write depth frames to scan/."""
        res, _ = run_step("scan", workspace, as_json)
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(res.kinds.items()))
        info(f"scan: {res.poses} poses, {res.frames} frames ({kinds})")
        info(f"valid pixels {100 * res.valid_fraction:.1f}%, "
             f"no return {100 * res.no_return_fraction:.1f}%")
        info(f"path {res.path_length_m:.0f} m, closest approach {res.min_clearance_m:.2f} m")

    @app.command("import-depth")
    def import_depth(
        workspace: Path = typer.Argument(..., help="workspace to write scan/ into"),
        src: Path = typer.Argument(..., help="folder of the depth sequence"),
        layout: str = typer.Option("auto", "--layout", help="tum, open3d or auto"),
        intrinsics: Path = typer.Option(None, "--intrinsics",
                                        help="PinholeCameraIntrinsic JSON (TUM default: "
                                        "Freiburg 1; Open3D: the JSON in SRC)"),
        depth_scale: float = typer.Option(None, "--depth-scale",
                                          help="depth units per metre (TUM 5000, Open3D 1000)"),
        max_dt: float = typer.Option(0.02, "--max-dt",
                                     help="TUM: largest depth-to-pose time difference (s)"),
        append: bool = typer.Option(False, "--append",
                                    help="add the frames to the earlier import (another sortie, "
                                    "same world frame) instead of replacing scan/"),
        as_json: bool = json_option(),
    ) -> None:
        """Convert a TUM RGB-D or Open3D depth sequence into scan/."""
        res, _ = run_step("import-depth", workspace, as_json, src=src, layout=layout,
                          intrinsics=intrinsics, depth_scale=depth_scale, max_dt=max_dt,
                          append=append)
        info(f"import-depth ({res.layout}): {res.frames} frames"
             + (f" appended to {res.appended_to} ({res.frames + res.appended_to} in scan/)"
                if append else "")
             + (f", {res.skipped} without a pose skipped" if res.skipped else "")
             + f", valid pixels {100 * res.valid_fraction:.1f}%"
             + (f", beyond range {100 * res.beyond_range_fraction:.1f}%"
                if res.beyond_range_fraction else ""))
