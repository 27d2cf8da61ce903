"""What the §5.2 evaluation protocol can give at best, and where plans differ (issue 11).

For one or more evaluated workspaces (default: the demo's three, ``work/demo/*``): scores a
*perfect, complete* reconstruction — dense Monte Carlo samples of the same GT mesh, through
the same voxel filter — with evaluate's own functions, so the protocol's ceiling (its
sampling floor on accuracy and completeness) is measured, not assumed; then prints each
workspace's whole-scene and structure scores (``eval/report.json``) and the GT share of
the ground.

    python benchmarks/eval_ceiling.py [WS ...]

Prints a table and writes benchmarks/results/eval_ceiling.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skyplan.config import load_config  # noqa: E402
from skyplan.geometry.accuracy import (  # noqa: E402
    distances,
    fscore,
    gt_samples,
    structure_scores,
)
from skyplan.geometry.registration import voxel_filter  # noqa: E402
from skyplan.geometry.sampling import sample_mesh_area  # noqa: E402
from skyplan.scenes import load_scene  # noqa: E402
from skyplan.steps.evaluate import _kept_triangles  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402


def ceiling(ws: Workspace, n: int, seed: int) -> dict:
    """Scores of n dense GT samples (voxel-filtered like a model) under the protocol."""
    cfg = load_config(ws.config_path)
    ev, scene = cfg.evaluate, load_scene(ws)
    F, labels, _ = _kept_triangles(scene, ev)
    gt = gt_samples(scene.vertices, F, ev.voxel_m, ev.gt_samples_per_voxel, ev.max_gt_samples,
                    int(cfg.seed))
    pts, _, _, _ = sample_mesh_area(np.asarray(scene.vertices, float), F, n, seed)
    rec = pts[voxel_filter(pts, ev.voxel_m)]
    d = distances(gt.points, rec, scene.vertices, F)
    tau = ev.threshold_m
    acc, comp = float((d.accuracy <= tau).mean()), float((d.completeness <= tau).mean())
    names = list(scene.label_names)
    g = labels[gt.triangles]
    ground = float(np.isin(g, [i for i, nm in enumerate(names) if nm == "ground"]).mean())
    return {"samples": n, "seed": seed, "accuracy": acc, "completeness": comp,
            "fscore": fscore(acc, comp), "error_median_m": float(np.median(d.accuracy)),
            "structure": structure_scores(g, names, d, tau), "ground_share_of_gt": ground}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("workspaces", nargs="*", type=Path,
                    default=[ROOT / "work/demo" / p for p in ("skyplan", "oblique", "lawnmower")])
    ap.add_argument("--samples", type=int, default=1_500_000)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/eval_ceiling.json")
    a = ap.parse_args()
    out = {"load_before": os.getloadavg()[0], "workspaces": {}}
    first = Workspace(a.workspaces[0])
    out["ceiling"] = [ceiling(first, a.samples, s) for s in (7, 8)]
    for c in out["ceiling"]:
        print(f"perfect model ({c['samples']} samples, seed {c['seed']}): accuracy "
              f"{c['accuracy']:.4f} completeness {c['completeness']:.4f} F {c['fscore']:.4f} "
              f"(structure F {c['structure']['fscore']:.4f}); median error "
              f"{c['error_median_m'] * 1000:.1f} mm; ground {100 * c['ground_share_of_gt']:.1f} "
              "% of the GT points")
    for p in a.workspaces:
        rep = json.loads((p / "eval/report.json").read_text())
        st = rep.get("structure") or {}
        row = {k: rep[k] for k in ("accuracy", "completeness", "fscore")} | {"structure": st}
        out["workspaces"][p.name] = row
        print(f"{p.name:10s} whole: acc {rep['accuracy']:.3f} comp {rep['completeness']:.3f} "
              f"F {rep['fscore']:.3f} | structure: acc {st.get('accuracy', float('nan')):.3f} "
              f"comp {st.get('completeness', float('nan')):.3f} "
              f"F {st.get('fscore', float('nan')):.3f}")
    out["load_after"] = os.getloadavg()[0]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    print(f"load {out['load_before']:.2f} -> {out['load_after']:.2f}; wrote {a.out}")


if __name__ == "__main__":
    main()
