"""Per-step CPU of one district block's chain (scan … export-missions), with cProfile.

Builds the survey-preset district site once (``init --scene district``, ``skyplan blocks``)
under ``--site`` (kept, so later runs reuse the same block workspaces), copies each block named
by ``--blocks`` to a fresh folder and runs its chain one step at a time in this process,
recording per step the wall, the process CPU (user + sys, all threads) and the 1-minute load
average before and after; ``--profile DIR`` also writes one cProfile file per step. At the end
it records the plan's quality (ground truth ≥ 3 views and h ≥ 3, the validation verdict,
viewpoints) and the SHA-256 of every output the manifests list, so two runs can be compared
byte for byte.

Usage: python benchmarks/district_block.py [--site DIR] [--blocks b00,b01] [--profile DIR]
       [--out benchmarks/results/district_block.json]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skyplan.pipeline import run_chain  # noqa: E402
from skyplan.site_run import STAGE_STEPS  # noqa: E402
from skyplan.steps import blocks, init  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402

SITE_CONFIG = {"preset": "survey"}


def load() -> float:
    return round(os.getloadavg()[0], 2)


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def site(path: Path) -> Path:
    """The district site with its block workspaces (built once)."""
    if not (path / "blocks.json").exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        cfg = path.parent / "district-site.json"
        cfg.write_text(json.dumps(SITE_CONFIG))
        init.run(path, cfg, scene="district")
        blocks.run(Workspace(path))
    return path


def run_block(src: Path, dst: Path, prof: Path | None) -> dict:
    """Run the block's stage-1 chain step by step on a copy ``dst`` of ``src``."""
    shutil.copytree(src, dst)
    ws = Workspace(dst)
    steps = []
    for name in STAGE_STEPS[0][1]:
        l0, t0, c0 = load(), time.perf_counter(), cpu_s()
        if prof is not None:
            p = cProfile.Profile()
            p.enable()
        rep = run_chain(ws, name, name)
        if prof is not None:
            p.disable()
            prof.mkdir(parents=True, exist_ok=True)
            p.dump_stats(str(prof / f"{src.name}-{name}.prof"))
        steps.append({"step": name, "ran": rep.ran == [name],
                      "wall_s": round(time.perf_counter() - t0, 2),
                      "cpu_s": round(cpu_s() - c0, 2), "load_before": l0, "load_after": load()})
        print(src.name, steps[-1], flush=True)
    cov = json.loads(ws.coverage_report.read_text())["surfaces"]
    gt = cov.get("gt", {})
    outputs = {}
    for m in sorted((dst / "manifests").glob("*.json")):
        outputs.update(json.loads(m.read_text()).get("outputs", {}))
    return {"block": src.name, "steps": steps,
            "cpu_s": round(sum(s["cpu_s"] for s in steps), 2),
            "wall_s": round(sum(s["wall_s"] for s in steps), 2),
            "viewpoints": cov["fused"]["n_viewpoints"],
            "gt_frac_ge3": gt.get("frac_ge3"), "gt_frac_h_ge3": gt.get("frac_h_ge3"),
            "fused_frac_ge3": cov["fused"]["frac_ge3"],
            "validated": json.loads(ws.validation.read_text())["ok"],
            "outputs_sha256": outputs}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--site", default=str(Path(tempfile.gettempdir()) / "skyplan-district-site"))
    ap.add_argument("--blocks", default="b00")
    ap.add_argument("--profile", default=None)
    ap.add_argument("--keep", action="store_true", help="keep the block copies")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"
                                         / "district_block.json"))
    args = ap.parse_args()
    root = site(Path(args.site))
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-block-"))
    env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")}
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, shared", "env": env,
           "config": SITE_CONFIG, "blocks": []}
    try:
        for bid in args.blocks.split(","):
            out["blocks"].append(run_block(root / "blocks" / bid, tmp / bid,
                                           Path(args.profile) if args.profile else None))
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            print("kept", tmp)
    out["cpu_s"] = round(sum(b["cpu_s"] for b in out["blocks"]), 2)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print("cpu_s", out["cpu_s"], "wrote", args.out)


if __name__ == "__main__":
    main()
