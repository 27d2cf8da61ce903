"""Benchmark: skyplan's plan against the traditional flights on every built-in scene.

For each scene it builds one workspace per plan — ``skyplan`` (scan, fuse, viewpoints) and
the baselines (``lawnmower``, ``oblique`` and optionally ``double-grid``, ``orbit``, placed on
the ground-truth footprint) — then runs the shared chain (coverage, assign, route, capture,
reconstruct, evaluate) on each through the CLI, and finally ``skyplan compare``. A step whose
command does not exist yet is reported as missing (with the rest of that chain); a step that
fails is reported with its error line. Writes ``benchmarks/results/compare.json`` and a
Markdown table per scene (``benchmarks/results/compare_<scene>.md``).

    python benchmarks/compare.py [--scenes pavilion complex sculpture] [--gsd 0.002]
        [--patterns lawnmower oblique] [--until evaluate] [--work work/bench-compare]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ["coverage", "assign", "route", "validate", "capture", "reconstruct", "evaluate"]
SKYPLAN = ["scan", "fuse", "viewpoints"]
OPTIONAL = {"coverage", "validate"}  # the chain goes on without them


def _cli(*args) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS=os.environ.get(
        "OMP_NUM_THREADS", "2"))
    return subprocess.run([sys.executable, "-m", "skyplan", "-q", *map(str, args)], cwd=ROOT,
                          env=env, capture_output=True, text=True)


def _missing(proc: subprocess.CompletedProcess) -> bool:
    return proc.returncode != 0 and "No such command" in (proc.stderr + proc.stdout)


def _chain(ws: Path, plan: str, until: str) -> dict:
    steps = [("baseline", ["--pattern", plan])] if plan != "skyplan" else [
        (s, []) for s in SKYPLAN]
    stop = SHARED.index(until) + 1 if until in SHARED else len(SHARED)
    steps += [(s, []) for s in SHARED[:stop]]
    log: dict = {}
    for name, extra in steps:
        if log and any(v["status"] in ("missing", "failed") for k, v in log.items()
                       if k not in OPTIONAL):
            log[name] = {"status": "not run"}
            continue
        t0 = time.time()
        proc = _cli(name, ws, *extra)
        wall = round(time.time() - t0, 2)
        if _missing(proc):
            log[name] = {"status": "missing"}
        elif proc.returncode != 0:
            line = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
            log[name] = {"status": "failed", "wall_s": wall, "error": line}
        else:
            log[name] = {"status": "ok", "wall_s": wall}
    return log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["pavilion", "complex", "sculpture"])
    ap.add_argument("--patterns", nargs="+", default=["lawnmower", "oblique"])
    ap.add_argument("--gsd", type=float, default=0.002, help="target GSD (m) of every plan")
    ap.add_argument("--until", default="evaluate", choices=SHARED, help="last shared step")
    ap.add_argument("--work", type=Path, default=ROOT / "work" / "bench-compare")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "compare.json")
    args = ap.parse_args()

    args.work.mkdir(parents=True, exist_ok=True)
    cfg_file = args.work / "bench.yaml"
    cfg_file.write_text(f"planning:\n  gsd_m: {args.gsd}\n")
    results = {"benchmark": "compare", "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                           "python": platform.python_version()},
               "gsd_m": args.gsd, "scenes": {}}
    t_all = time.time()
    for scene in args.scenes:
        plans = ["skyplan", *args.patterns]
        entry = {"steps": {}, "compare": None}
        paths = []
        for plan in plans:
            ws = args.work / scene / plan
            if ws.exists():
                import shutil

                shutil.rmtree(ws)
            proc = _cli("init", ws, "--config", cfg_file, "--scene", scene)
            if proc.returncode != 0:
                entry["steps"][plan] = {"init": {"status": "failed",
                                                 "error": proc.stderr.strip()}}
                continue
            print(f"[{scene}] {plan} ...", flush=True)
            entry["steps"][plan] = _chain(ws, plan, args.until)
            paths.append(ws)
        out_json = args.work / scene / "compare.json"
        md = args.out.parent / f"compare_{scene}.md"
        md.parent.mkdir(parents=True, exist_ok=True)
        proc = _cli("compare", *paths, "--json", out_json, "--markdown", md,
                    "--plots", args.work / scene / "plots")
        if out_json.exists():
            entry["compare"] = json.loads(out_json.read_text())
            print(md.read_text())
        else:
            entry["compare_error"] = proc.stderr.strip()
        results["scenes"][scene] = entry
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    results["wall_s"] = round(time.time() - t_all, 1)
    results["peak_rss_children_mib"] = round(ru.ru_maxrss / 1024, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {args.out} ({results['wall_s']} s)")


if __name__ == "__main__":
    main()
