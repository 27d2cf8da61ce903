"""Benchmark the large-scale path on the generated district (paper §4, §5.3).

1. `skyplan blocks` on the built-in district at ``planning.gsd_m: 0.015``: wall time, peak
   memory, blocks, buildings.
2. Partition cost and block count as the drone endurance shrinks (≈ 4, 16, ≥ 50 blocks).
3. `skyplan run --blocks` on the first ``--limit`` blocks (through ``--to``), once with one
   worker and once with two, each on a fresh copy: wall time, peak memory per worker.
4. `skyplan schedule` (from the partition's estimates and any blocks that ran): T_total(N)
   against the paper's §5.3 ratios (N = 2: 63 %, N ≥ 3: 53 % of N = 1).

Usage: python benchmarks/district.py [--limit 2] [--to export-missions] [--workers 1,2] [--out F]
Each run records its wall, CPU (this process and its reaped Dask workers) and, per block, the
stage-1 estimate against the planned scan path, the frames and every step's wall.
Writes benchmarks/results/district.json. The machine is shared: the 1-minute load average is
recorded before and after every timed part.
"""

from __future__ import annotations

import argparse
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

from skyplan.config import load_config, with_overrides  # noqa: E402
from skyplan.geometry.blocks import partition, site_raster  # noqa: E402
from skyplan.scenes import get_scene  # noqa: E402
from skyplan.site_run import run_site  # noqa: E402
from skyplan.steps import blocks, init, schedule  # noqa: E402
from skyplan.workspace import Workspace  # noqa: E402

SITE_CONFIG = {"preset": "survey"}  # 15 mm GSD, a map sized for it (skyplan/presets)


def load() -> float:
    return round(os.getloadavg()[0], 2)


def cpu_s() -> float:
    """User + system CPU of this process and its reaped children (the Dask workers)."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def block_facts(site: Path, ids: list[str]) -> list[dict]:
    """Per block: stage-1 estimate vs the planned scan path, frames, and every step's wall."""
    index = {b["id"]: b for b in json.loads((site / "blocks.json").read_text())["blocks"]}
    out = []
    for bid in ids:
        man = site / index[bid]["workspace"] / "manifests"
        steps = {p.stem: json.loads(p.read_text()) for p in sorted(man.glob("*.json"))}
        scan = steps.get("scan", {})
        speed = Workspace(site / index[bid]["workspace"]).load_config().drone
        flown = (scan["path_length_m"] / speed.speed_mps + speed.takeoff_landing_s
                 if "path_length_m" in scan else None)
        out.append({"id": bid, "stage1_estimate_s": index[bid]["estimate"]["stage1_s"],
                    "stage1_path_s": round(flown, 1) if flown else None,
                    "scan_path_m": scan.get("path_length_m"), "frames": scan.get("frames"),
                    "step_wall_s": {k: v["wall_s"] for k, v in steps.items() if "wall_s" in v}})
    return out


def peak_mib() -> float:
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=int, default=2, help="blocks to run through the chain")
    ap.add_argument("--to", default="export-missions", help="last step of the block runs")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "district.json"))
    args = ap.parse_args()
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, shared with other jobs",
           "config": SITE_CONFIG}
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-district-"))
    try:
        cfg_file = tmp / "site.yaml"
        cfg_file.write_text(json.dumps(SITE_CONFIG))
        site = tmp / "site"
        l0, t0 = load(), time.perf_counter()
        init.run(site, cfg_file, scene="district")
        t_init = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = blocks.run(Workspace(site))
        out["blocks_step"] = {"init_s": round(t_init, 2),
                              "blocks_s": round(time.perf_counter() - t0, 2),
                              "blocks": len(res.blocks.blocks),
                              "buildings": res.blocks.site["buildings"],
                              "peak_rss_mib": peak_mib(), "load_before": l0,
                              "load_after": load()}
        print("blocks:", out["blocks_step"], flush=True)

        scene = get_scene("district")
        growth = []
        for endurance in (12000.0, 3000.0, 1500.0, 900.0):
            cfg = with_overrides(load_config(cfg_file), {"drone.endurance_s": endurance},
                                 "endurance sweep")
            l0, t0 = load(), time.perf_counter()
            r = site_raster(scene.vertices, scene.triangles, scene.visible_mask(), cfg)
            lo, hi = scene.bounds
            regs = partition(r, lo[:2], hi[:2], cfg)
            growth.append({"endurance_s": endurance, "blocks": len(regs),
                           "partition_s": round(time.perf_counter() - t0, 2),
                           "estimated_flight_s": round(sum(g.stage1_s + g.stage2_s
                                                           for g in regs), 1),
                           "all_fit": all(g.fits for g in regs),
                           "load_before": l0, "load_after": load()})
            print("partition:", growth[-1], flush=True)
        out["partition_growth"] = growth

        ids = [b.id for b in res.blocks.blocks[:args.limit]]
        runs = []
        for w in [int(x) for x in args.workers.split(",")] if ids else []:
            copy = tmp / f"run{w}"
            shutil.copytree(site, copy)
            l0, t0, c0 = load(), time.perf_counter(), cpu_s()
            rep = run_site(Workspace(copy), None, args.to, workers=w, only=ids)
            runs.append({"workers": w, "blocks": ids, "to": args.to,
                         "wall_s": round(time.perf_counter() - t0, 2),
                         "cpu_s": round(cpu_s() - c0, 1), "failed": rep.failed,
                         "per_block": block_facts(copy, ids),
                         "peak_rss_mib_per_worker": sorted(rep.peak_rss_mib.values()),
                         "load_before": l0, "load_after": load()})
            print("run:", runs[-1], flush=True)
        out["runs"] = runs
        if len(runs) >= 2:
            out["speedup_2_vs_1"] = round(runs[0]["wall_s"] / runs[1]["wall_s"], 3)

        s = schedule.run(Workspace(tmp / f"run{runs[-1]['workers']}")) if runs else \
            schedule.run(Workspace(site))
        t1 = s.curve[0][1]
        out["schedule"] = {"chosen_n": s.n, "t_total_s": round(s.t_total_s, 1),
                           "t_eq11_s": round(s.t_eq11_s, 1),
                           "ratio_to_n1": {n: round(t / t1, 3) for n, t, _ in s.curve},
                           "paper_ratio_to_n1": {"2": 0.63, "3": 0.53, "4": 0.53}}
        print("schedule:", out["schedule"], flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
