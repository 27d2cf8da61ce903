"""numba compile cost on a fresh checkout, and what the per-user kernel cache saves.

Makes two fresh ``git clone``s of this repository's HEAD (no ``__pycache__``: what a new
checkout or install starts with) and one empty kernel cache (``SKYPLAN_NUMBA_CACHE``), builds
a small site (``tests.site_fixtures``: two 20 m x 16 m city blocks) and runs block b00's
chain (scan … export-missions) in a child process, three times, each on a fresh copy of the
block: in clone A with the empty cache (every kernel compiles), in clone A again, and in clone
B (a second fresh checkout of the same code, same cache). Per run: the child's CPU (user +
sys), wall, the 1-minute load before and after, and per compiled kernel its cache hits,
misses and signatures. Writes ``benchmarks/results/jit_cache.json``.

Usage: python benchmarks/jit_cache.py [--out FILE] [--keep]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, types
from skyplan.pipeline import run_chain
from skyplan.workspace import Workspace
run_chain(Workspace(sys.argv[1]), "scan", "export-missions")
from numba.core.registry import CPUDispatcher
out = {}
for name, mod in sorted(sys.modules.items()):
    if not name.startswith("skyplan.") or not isinstance(mod, types.ModuleType):
        continue
    for attr, obj in sorted(vars(mod).items()):
        if isinstance(obj, CPUDispatcher) and getattr(obj, "__module__", "") == name:
            st = obj.stats
            if obj.signatures:
                out[f"{name}.{attr}"] = {"signatures": len(obj.signatures),
                                         "hits": sum(st.cache_hits.values()),
                                         "misses": sum(st.cache_misses.values())}
print("KERNELS " + json.dumps(out))
"""


def load() -> float:
    return round(os.getloadavg()[0], 2)


def child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def clone(dst: Path) -> Path:
    subprocess.run(["git", "clone", "-q", "--no-hardlinks", str(REPO), str(dst)], check=True)
    return dst


def tiny_site(root: Path) -> Path:
    """The two-block test site, partitioned (built with this checkout's code)."""
    sys.path.insert(0, str(REPO))
    from skyplan.steps import blocks
    from tests.site_fixtures import TINY_CONFIG, make_site, tiny_site_scene

    ws = make_site(root, tiny_site_scene(2), TINY_CONFIG)
    blocks.run(ws)
    return root / "blocks" / "b00"


def run(checkout: Path, block: Path, work: Path, cache: Path, label: str) -> dict:
    dst = work / label
    shutil.copytree(block, dst)
    env = dict(os.environ, PYTHONPATH=str(checkout), SKYPLAN_NUMBA_CACHE=str(cache))
    for k in ("NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES"):
        env.pop(k, None)
    l0, t0, c0 = load(), time.perf_counter(), child_cpu()
    r = subprocess.run([sys.executable, "-c", CHILD, str(dst)], cwd=checkout, env=env,
                       capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, child_cpu() - c0
    if r.returncode != 0:
        raise SystemExit(f"{label}: the chain failed:\n{r.stderr[-3000:]}")
    kernels = json.loads(r.stdout.split("KERNELS ", 1)[1])
    out = {"run": label, "checkout": checkout.name, "cpu_s": round(cpu, 2),
           "wall_s": round(wall, 2), "load_before": l0, "load_after": load(),
           "kernels": len(kernels),
           "signatures": sum(k["signatures"] for k in kernels.values()),
           "cache_hits": sum(k["hits"] for k in kernels.values()),
           "cache_misses": sum(k["misses"] for k in kernels.values()),
           "multi_signature": {n: k["signatures"] for n, k in kernels.items()
                               if k["signatures"] > 1}}
    print(json.dumps(out), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "jit_cache.json"))
    ap.add_argument("--keep", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="skyplan-jit-"))
    try:
        commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=True).stdout.strip()
        a, b = clone(tmp / "clone_a"), clone(tmp / "clone_b")
        block = tiny_site(tmp / "site")
        cache = tmp / "kernels"
        runs = [run(a, block, tmp / "work", cache, "A, empty cache"),
                run(a, block, tmp / "work", cache, "A again"),
                run(b, block, tmp / "work", cache, "B, fresh clone, same cache")]
        res = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, shared",
               "commit": commit, "env": {k: os.environ.get(k) for k in
                                         ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")},
               "runs": runs,
               "compile_cpu_s": round(runs[0]["cpu_s"] - runs[1]["cpu_s"], 2)}
        Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
        print("compile CPU ≈", res["compile_cpu_s"], "s; wrote", args.out)
    finally:
        if args.keep:
            print("kept", tmp)
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
