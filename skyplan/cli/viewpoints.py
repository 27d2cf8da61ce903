"""Viewpoint commands: `viewpoints` and `coverage`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import info

ORDER = 40



def register(app: typer.Typer) -> None:
    @app.command()
    def viewpoints(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        method: str = typer.Option(None, "--method",
                                   help="tangent (paper §3.2) or normal (TSDF gradient); saved "
                                   "as planning.method in WS/skyplan.yaml"),
        full: bool = typer.Option(False, "--full",
                                  help="plan from scratch even when the earlier plan could be "
                                  "updated incrementally (viewpoints.incremental)"),
        as_json: bool = json_option(),
    ) -> None:
        """Best-coverage viewpoints from the fused voxel map -> WS/viewpoints.json (+ .csv);
        after a map change, an update of the earlier plan (kept/removed/added reported)."""
        _, ws = run_step("viewpoints", workspace, as_json, {"planning.method": method},
                         f"--method {method}", full=full)
        info(f"wrote {ws.viewpoints} and {ws.viewpoints_csv}")

    @app.command()
    def coverage(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        as_json: bool = json_option(),
    ) -> None:
        """Coverage and reconstructability of WS/viewpoints.json -> WS/coverage/."""
        res, ws = run_step("coverage", workspace, as_json)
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
            g = s.get("view_graph")
            if g:
                weak = g["weakest_links"][0] if g["weakest_links"] else None
                br = ("" if not g.get("bridge_views") else
                      f"; {g['components_without_bridges']} without its {g['bridge_views']} "
                      "bridge views")
                info(f"  view graph: {g['components']} component(s) {g['component_sizes'][:6]}, "
                     f"{g['links']} links" + (f", weakest {weak['a']}–{weak['b']} "
                                               f"({weak['shared']} shared)" if weak else "")
                     + br)
        info(f"wrote {ws.coverage_report}")
