"""Photo commands: `capture`, `reconstruct`, `evaluate`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 70



def register(app: typer.Typer) -> None:
    @app.command()
    def capture(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        as_json: bool = json_option(),
    ) -> None:
        """Render the planned photos of the ground-truth scene (JPEG + EXIF, poses)."""
        res, ws = run_step("capture", workspace, as_json)
        info(f"captured {res.n_images} photos {res.width}x{res.height} px "
             f"({res.images_per_s:.1f} images/s, GSD x{res.gsd_scale:g} of full size) "
             f"-> {ws.images_dir}")

    @app.command()
    def reconstruct(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        images: Path = typer.Option(None, "--images", help="reconstruct this folder of photos "
                                    "(EXIF only) instead of WS/images"),
        as_json: bool = json_option(),
    ) -> None:
        """Structure from motion (COLMAP), geo-registered to the mission frame."""
        res, ws = run_step("reconstruct", workspace, as_json, images=images)
        r = res.report
        geo = r["georegistration"]
        geo_txt = (f"geo-registered from {geo['source']} (camera centres within "
                   f"{geo['centre_error_median_m']:.3f} m median)" if res.georegistered
                   else "NOT geo-registered (" + geo.get("note", "no positions") + ")")
        merged = (f", {r['merged_models']} models merged" if r["merged_models"] > 1 else "")
        info(f"registered {res.registered}/{res.captured} images in one model{merged}, "
             f"{res.points} points, reprojection error {res.mean_reprojection_error_px:.2f} px "
             f"({res.matching} matching, {res.mapper} mapping); {geo_txt}")
        d = r["dense"]
        info((f"dense ({d['method']}): {ws.sfm_dense.name}, {ws.sfm_mesh.name} — " if res.dense
              else "sparse only: ") + d["note"])

    @app.command()
    def evaluate(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        as_json: bool = json_option(),
    ) -> None:
        """Score the reconstruction against the ground truth (paper §5.2 protocol)."""
        res, ws = run_step("evaluate", workspace, as_json)
        r = res.report
        info(f"error median {r['error_median_m']:.3f} m, p90 {r['error_p90_m']:.3f} m; at "
             f"tau {r['tau_m']:g} m: accuracy {r['accuracy']:.3f}, completeness "
             f"{r['completeness']:.3f}, F-score {r['fscore']:.3f} -> {ws.eval_report}")
        st = r.get("structure")
        if st:
            info(f"structure ({', '.join(st['regions'])}): accuracy {st['accuracy']:.3f}, "
                 f"completeness {st['completeness']:.3f}, F-score {st['fscore']:.3f}")
