"""Benchmark: skyplan's plan against the traditional flights on every built-in scene.

For each scene it builds one workspace per plan: ``skyplan`` (scan, fuse, viewpoints) and
the baselines (``lawnmower``, ``oblique``; optionally ``double-grid``, ``orbit``), which get a
copy of skyplan's scan and voxel map (route and validate need it) and are placed on it. Then
it runs the shared chain (coverage, assign, route, validate, capture, reconstruct, evaluate)
on each through the CLI, and ``skyplan compare``. A step whose command does not exist is
reported as missing (and the rest of that chain as not run); a step that fails is reported
with its error line. Writes ``benchmarks/results/compare.json`` and a Markdown table per
scene (``benchmarks/results/compare_<scene>.md``).

    python benchmarks/compare.py [--scenes pavilion complex sculpture] [--gsd 0.001]
        [--patterns lawnmower oblique] [--until evaluate] [--work work/bench-compare]

Airports are picked on open, scanned ground around the scene (the default fleet's airports
lie outside the small scenes' scanned area).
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


def pick_airports(ws: Path, n: int = 2) -> list[list[float]] | None:
    """Airports on open, scanned ground around the scene: take-off columns free of occupied
    and unknown voxels within the safety distance, as far apart as possible."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from skyplan.formats.voxels import FREE, read_voxel_map
    from skyplan.scenes import load_scene
    from skyplan.workspace import Workspace

    w = Workspace(ws)
    if not w.occupancy.exists():
        return None
    cfg = w.load_config()
    vm = read_voxel_map(w.occupancy)
    lo, hi = load_scene(w).object_bounds()
    s = cfg.drone.safety_distance_m
    top = max(cfg.drone.min_altitude_m, s + vm.voxel_size) + s + 2.0
    cands = []
    for off in (4.0, 6.0, 8.0, 10.0):
        for t in np.linspace(0, 2 * np.pi, 48, endpoint=False):
            c = 0.5 * (lo + hi)
            r = 0.5 * np.hypot(*(hi - lo)[:2]) + off
            x, y = c[0] + r * np.cos(t), c[1] + r * np.sin(t)
            g = np.stack(np.meshgrid(np.linspace(x - s, x + s, 7), np.linspace(y - s, y + s, 7),
                                     np.arange(vm.voxel_size, top, 0.5 * vm.voxel_size),
                                     indexing="ij"), -1).reshape(-1, 3)
            if np.all(vm.state_at(g) == FREE):
                cands.append((x, y))
        if len(cands) >= n:
            break
    if len(cands) < n:
        return None
    cands = np.array(cands)
    d = np.linalg.norm(cands[:, None] - cands[None], axis=-1)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    picks = [cands[i], cands[j]][:n]
    return [[round(float(p[0]), 2), round(float(p[1]), 2), 0.0] for p in picks]


def set_airports(ws: Path, airports: list[list[float]]) -> None:
    import yaml

    p = ws / "skyplan.yaml"
    cfg = yaml.safe_load(p.read_text())
    for d, a in zip(cfg["fleet"]["drones"], airports, strict=False):
        d["airport"] = a
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))


def share_map(src: Path, dst: Path) -> None:
    """Give a baseline workspace the same scan and voxel map as skyplan's (route and validate
    need the map; the baseline then places its grid on it)."""
    import shutil

    for sub in ("scan", "voxels"):
        if (src / sub).exists():
            shutil.copytree(src / sub, dst / sub)
    for step in ("scan", "fuse"):
        m = src / "manifests" / f"{step}.json"
        if m.exists():
            (dst / "manifests").mkdir(exist_ok=True)
            shutil.copy(m, dst / "manifests" / m.name)


def _done(ws: Path, step: str) -> bool:
    """A step already ran in this workspace (its manifest exists) — for --resume."""
    return (ws / "manifests" / f"{step}.json").exists() or (
        step == "validate" and (ws / "validation.json").exists())


def _chain(ws: Path, plan: str, until: str, airports=None, resume: bool = False) -> dict:
    steps = [("baseline", ["--pattern", plan])] if plan != "skyplan" else [
        (s, []) for s in SKYPLAN]
    stop = SHARED.index(until) + 1 if until in SHARED else len(SHARED)
    steps += [(s, []) for s in SHARED[:stop]]
    log: dict = {}
    for name, extra in steps:
        if name == "viewpoints" and airports is None:
            airports = pick_airports(ws)
            if airports:
                set_airports(ws, airports)
                log["airports"] = airports
        if log and any(v["status"] in ("missing", "failed") for k, v in log.items()
                       if k not in OPTIONAL and isinstance(v, dict)):
            log[name] = {"status": "not run"}
            continue
        if resume and _done(ws, name):
            log[name] = {"status": "ok", "cached": True}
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
    ap.add_argument("--gsd", type=float, default=0.001, help="target GSD (m) of every plan")
    ap.add_argument("--until", default="evaluate", choices=SHARED, help="last shared step")
    ap.add_argument("--work", type=Path, default=ROOT / "work" / "bench-compare")
    ap.add_argument("--resume", action="store_true",
                    help="keep existing workspaces and skip the steps they already ran")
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
            fresh = not (args.resume and (ws / "skyplan.yaml").exists())
            if fresh and ws.exists():
                import shutil

                shutil.rmtree(ws)
            proc = _cli("init", ws, "--config", cfg_file, "--scene", scene) if fresh else None
            if proc is not None and proc.returncode != 0:
                entry["steps"][plan] = {"init": {"status": "failed",
                                                 "error": proc.stderr.strip()}}
                continue
            print(f"[{scene}] {plan} ...", flush=True)
            airports = None
            if plan != "skyplan" and fresh:
                share_map(args.work / scene / "skyplan", ws)
                airports = entry["steps"].get("skyplan", {}).get("airports")
                if airports:
                    set_airports(ws, airports)
            entry["steps"][plan] = _chain(ws, plan, args.until, airports, args.resume)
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
