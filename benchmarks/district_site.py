"""The whole built-in district, as a user runs it: init → blocks → run --blocks → schedule.

Runs the four CLI commands one after the other in a scratch folder (``--dir``, removed unless
``--keep``), each as a child process, and records per command its wall, CPU (user + sys of
the command and every process it waited for: the Dask workers included) and peak RSS (the
largest single process), with the 1-minute load average before and after; then, from the
site's files, per block every step's wall, the viewpoints planned in the blocks against
those the site keeps, each block's validation verdict and the schedule's choice.

Usage: python benchmarks/district_site.py [--workers 2] [--to export-missions] [--dir D]
       [--keep] [--out F]
Writes benchmarks/results/district_site.json. The target of issue 12: ≤ 30 min with
``--workers 2`` on 2 cores, peak ≤ 4 GiB per worker.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SITE_CONFIG = {"preset": "survey"}  # 15 mm GSD, a map sized for it (skyplan/presets)


def load() -> float:
    return round(os.getloadavg()[0], 2)


def timed(args: list[str], cwd: Path, log: Path) -> dict:
    """Run ``python -m skyplan ARGS``; wall, CPU and peak RSS of it and its children."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    l0, t0 = load(), time.perf_counter()
    with open(log, "w") as f:
        p = subprocess.Popen([sys.executable, "-m", "skyplan", *args], cwd=cwd, env=env,
                             stdout=f, stderr=subprocess.STDOUT)
        _, status, ru = os.wait4(p.pid, 0)
    rc = os.waitstatus_to_exitcode(status)
    return {"command": "skyplan " + " ".join(args), "rc": rc,
            "wall_s": round(time.perf_counter() - t0, 2),
            "cpu_user_s": round(ru.ru_utime, 1), "cpu_sys_s": round(ru.ru_stime, 1),
            "peak_rss_mib": round(ru.ru_maxrss / 1024.0, 1),
            "load_before": l0, "load_after": load()}


def collect(site: Path) -> dict:
    """What the site's files say: step walls, viewpoints planned and kept, verdicts."""
    blocks = json.loads((site / "blocks.json").read_text())["blocks"]
    steps, per_block, valid = Counter(), [], Counter()
    for b in blocks:
        ws = site / b["workspace"]
        walls = {p.stem: json.loads(p.read_text()).get("wall_s")
                 for p in sorted((ws / "manifests").glob("*.json"))}
        steps.update({k: v for k, v in walls.items() if v is not None})
        vps = json.loads((ws / "viewpoints.json").read_text())["viewpoints"] \
            if (ws / "viewpoints.json").exists() else []
        ok = json.loads((ws / "validation.json").read_text()).get("ok") \
            if (ws / "validation.json").exists() else None
        valid[str(ok)] += 1
        per_block.append({"id": b["id"], "viewpoints": len(vps), "validated": ok,
                          "step_wall_s": walls})
    out = {"blocks": len(blocks), "validated": dict(valid),
           "step_wall_s_sum": {k: round(v, 1) for k, v in sorted(steps.items())},
           "per_block": per_block}
    if (site / "viewpoints.json").exists():
        meta = json.loads((site / "viewpoints.json").read_text())
        out["site_viewpoints"] = len(meta["viewpoints"])
        out["planned_in_blocks"] = meta["meta"].get("planned_in_blocks")
    if (site / "schedule.json").exists():
        s = json.loads((site / "schedule.json").read_text())
        out["schedule"] = {k: s[k] for k in ("capture_drones", "t_total_s", "t_eq11_s",
                                             "ratio_to_n1", "curve") if k in s}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--to", default="export-missions")
    ap.add_argument("--dir", default=None, help="scratch folder (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" /
                                         "district_site.json"))
    args = ap.parse_args()
    tmp = Path(args.dir or tempfile.mkdtemp(prefix="district-site-"))
    tmp.mkdir(parents=True, exist_ok=True)
    out = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                       "python": platform.python_version()},
           "workers": args.workers, "to": args.to, "commands": []}
    try:
        (tmp / "site.yaml").write_text(json.dumps(SITE_CONFIG))
        for name, cmd in [("init", ["init", "site", "--config", "site.yaml", "--scene",
                                    "district"]),
                          ("blocks", ["blocks", "site"]),
                          ("run", ["run", "site", "--blocks", "--workers", str(args.workers),
                                   "--to", args.to]),
                          ("schedule", ["schedule", "site"])]:
            r = timed(cmd, tmp, tmp / f"{name}.log")
            out["commands"].append(r)
            print(name, r, flush=True)
            if r["rc"] != 0:
                print((tmp / f"{name}.log").read_text()[-2000:], file=sys.stderr)
                break
        c = out["commands"]
        out["total_wall_s"] = round(sum(r["wall_s"] for r in c), 1)
        out["total_cpu_s"] = round(sum(r["cpu_user_s"] + r["cpu_sys_s"] for r in c), 1)
        out["site"] = collect(tmp / "site")
        print({k: v for k, v in out["site"].items() if k != "per_block"})
        print(f"total: {out['total_wall_s']} s wall, {out['total_cpu_s']} CPU s")
    finally:
        if not args.keep and not args.dir:
            shutil.rmtree(tmp, ignore_errors=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
