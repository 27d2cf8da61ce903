"""`skyplan fuse`: depth frames into the TSDF voxel map and the planning occupancy grid."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 30


def register(app: typer.Typer) -> None:
    @app.command()
    def fuse(
        workspace: Path = typer.Argument(..., help="workspace folder (with scan/)"),
        as_json: bool = json_option(),
    ) -> None:
        """Fuse WS/scan/ into WS/voxels/ (TSDF, surface, mesh, occupancy + ESDF)."""
        r, ws = run_step("fuse", workspace, as_json)
        lo = ", ".join(f"{x:.1f}" for x in r.bounds_min)
        hi = ", ".join(f"{x:.1f}" for x in r.bounds_max)
        info(f"fused {r.frames} frames ({r.valid_pixels} depth pixels) into "
             f"{r.tsdf_voxels} TSDF voxels in {r.tsdf_blocks} blocks")
        info(f"surface: {r.surface_points} points, mesh {r.mesh_triangles} triangles, "
             f"{r.surface_area_m2:.1f} m2")
        info(f"grid {'x'.join(map(str, r.grid_shape))} voxels over [{lo}] .. [{hi}] m")
        info(f"grid: {r.unknown_fraction:.1%} unknown, {r.free_fraction:.1%} free, "
             f"{r.occupied_fraction:.2%} occupied")
        info(f"wrote {ws.rel(ws.voxels_dir)}/: " + ", ".join(p.name for p in r.outputs))
