"""Viewpoint commands: `viewpoints` and `coverage`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.ui import info

ORDER = 40



def register(app: typer.Typer) -> None:
    @app.command()
    def viewpoints(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        method: str = typer.Option(None, "--method",
                                   help="tangent (paper §3.2) or normal (TSDF gradient)"),
    ) -> None:
        """Best-coverage viewpoints from the fused voxel map -> WS/viewpoints.json (+ .csv)."""
        from skyplan.errors import ConfigError
        from skyplan.steps import viewpoints as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        cfg = ws.load_config()
        if method is not None:
            if method not in ("tangent", "normal"):
                raise ConfigError(f"unknown method {method!r}", "--method",
                                  "use tangent or normal")
            cfg = cfg.model_copy(update={"planning": cfg.planning.model_copy(
                update={"method": method})})
        step.run(ws, cfg)
        info(f"wrote {ws.viewpoints} and {ws.viewpoints_csv}")

    @app.command()
    def coverage(
        workspace: Path = typer.Argument(..., help="workspace folder"),
    ) -> None:
        """Coverage and reconstructability of WS/viewpoints.json -> WS/coverage/."""
        from skyplan.steps import coverage as step
        from skyplan.workspace import Workspace

        ws = Workspace(workspace)
        res = step.run(ws)
        for name, s in res.report["surfaces"].items():
            info(f"{name}: {s['area_m2']:.1f} m², ≥1 view {s['frac_ge1']:.1%}, "
                 f"≥{s['k']} views {s['frac_ge3']:.1%}, h ≥ 3 {s['frac_h_ge3']:.1%}")
            if "overlap" in s:
                o = s["overlap"]
                info(f"  overlap front/side median {o['front_median']:.0%}/"
                     f"{o['side_median']:.0%} (asked {o['asked'][0]:.0%}/{o['asked'][1]:.0%}),"
                     f" both met by {o['met_frac']:.0%} of the photos")
            for region, r in s.get("per_region", {}).items():
                ceil = ("" if r.get("ceiling_ge3") is None else
                        f", ceiling (≥{s['k']} valid poses) {r['ceiling_ge3']:.1%}, ≥{s['k']}"
                        f" views {(r['frac_ge3_of_ceiling'] or 0):.1%} of it")
                ov = ("" if "photos" not in r else
                      f"; {r['photos']} photos, overlap front/side median "
                      f"{r['overlap_front_median']:.0%}/{r['overlap_side_median']:.0%}, "
                      f"both met {r['overlap_met_frac']:.0%}")
                info(f"  {region}: {r['area_m2']:.1f} m², ≥{s['k']} views "
                     f"{r['frac_ge3']:.1%}, h ≥ 3 {r['frac_h_ge3']:.1%}{ceil}{ov}")
        info(f"wrote {ws.coverage_dir}/report.json")
