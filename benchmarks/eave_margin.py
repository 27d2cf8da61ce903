"""Ground-truth coverage per region against the planner's incidence margin (issue 10/17).

Builds the demo's workspace (pavilion, ``demo`` preset: init, scan, fuse) once, then for
each ``viewpoints.incidence_margin_deg`` plans a full set of viewpoints on the same fused
map and scores it with ``skyplan coverage`` (ground truth, views counted at
``planning.incidence_max_deg``). Reported per margin: views, GT area with >= k views per
region, each region's geometric ceiling, and the step times.

    python benchmarks/eave_margin.py [--margins 0 5 10 15 20] [--scene pavilion]

Prints a table and writes benchmarks/results/eave_margin.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "2")

from skyplan.config import PRESET_DIR  # noqa: E402
from skyplan.steps import coverage, fuse, init, scan, viewpoints  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def load() -> float:
    return round(os.getloadavg()[0], 2)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="pavilion")
    ap.add_argument("--margins", type=float, nargs="+", default=[0.0, 5.0, 10.0, 15.0, 20.0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results"
                    / "eave_margin.json")
    args = ap.parse_args()
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "scene": args.scene,
           "preset": "demo", "load_before": load(), "runs": []}
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-eave-"))
    try:
        ws = Workspace(tmp / "ws")
        init.run(ws.root, PRESET_DIR / "demo.yaml", scene=args.scene)
        scan.run(ws)
        fuse.run(ws, progress=False)
        base = ws.load_config()
        for m in args.margins:
            cfg = base.model_copy(update={"viewpoints": base.viewpoints.model_copy(
                update={"incidence_margin_deg": m})})
            t0 = time.perf_counter()
            res = viewpoints.run(ws, cfg, full=True)
            t_plan = time.perf_counter() - t0
            t0 = time.perf_counter()
            cov = coverage.run(ws, cfg)
            t_cov = time.perf_counter() - t0
            gt = json.loads(ws.coverage_report.read_text())["surfaces"]["gt"]
            row = {"margin_deg": m, "views": len(res.viewpoints.viewpoints),
                   "frac_ge3": round(gt["frac_ge3"], 4), "viewpoints_s": round(t_plan, 1),
                   "coverage_s": round(t_cov, 1),
                   "regions": {r: {"frac_ge3": round(v["frac_ge3"], 4),
                                   "ceiling_ge3": round(v.get("ceiling_ge3") or 0.0, 4)}
                               for r, v in gt["per_region"].items()}}
            del cov
            out["runs"].append(row)
            regs = "  ".join(f"{r} {v['frac_ge3']:.1%} (ceiling {v['ceiling_ge3']:.1%})"
                             for r, v in row["regions"].items())
            print(f"margin {m:4.1f}: {row['views']} views, GT >= 3 {row['frac_ge3']:.1%}; "
                  f"{regs}", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["load_after"] = load()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print("wrote", args.out, "load", out["load_before"], "->", out["load_after"])


if __name__ == "__main__":
    main()
