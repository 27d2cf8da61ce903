"""Dask's own CPU while a block runs: the local cluster, the client and the progress poll.

Starts the local cluster of ``skyplan run --blocks`` (:func:`skyplan.site_run._client`), submits
one task that sleeps ``--seconds`` (a stand-in for a block's chain that costs no CPU itself)
and waits for it with :func:`skyplan.site_run._watch`, once with the progress poll fixed at
``POLL_S`` (``POLL_MAX_S = POLL_S``: the poll before its back-off) and once with the back-off;
records the CPU (user + sys) of this process (scheduler, client, poll) and of the worker and
nanny processes (psutil), with the 1-minute load before and after. The cluster runs with
``site_run.LOCAL_CLUSTER_CONFIG`` (distributed's background work slowed), or with
distributed's defaults under ``--distributed-defaults``. Writes
``benchmarks/results/dask_overhead.json``.

Usage: python benchmarks/dask_overhead.py [--seconds 120] [--workers 1]
       [--distributed-defaults] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skyplan import site_run  # noqa: E402
from skyplan.ui import set_quiet  # noqa: E402


def self_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _sleep(s: float) -> dict:
    """A block task's result shape, after ``s`` seconds of sleep."""
    time.sleep(s)
    return {"ran": [], "pid": os.getpid(), "peak_rss_mib": 0.0}


def _cpu_of_tree() -> float:
    """CPU (user + sys) of this process's descendants (nannies, workers), alive now."""
    import psutil

    tot = 0.0
    for p in psutil.Process().children(recursive=True):
        try:
            t = p.cpu_times()
            tot += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return tot


def one(seconds: float, workers: int, backoff: bool) -> dict:
    site_run.POLL_MAX_S = 16.0 if backoff else site_run.POLL_S
    l0 = round(os.getloadavg()[0], 2)
    client, cluster = site_run._client(workers, None)
    try:
        client.wait_for_workers(workers)
        time.sleep(2.0)  # start-up settled
        c0, w0, t0 = self_cpu(), _cpu_of_tree(), time.perf_counter()
        fut = client.submit(_sleep, seconds, pure=False)
        rep = site_run.SiteRunReport(blocks=1)
        site_run._watch(client, {fut: ("b00", "explore")}, {"b00": fut}, rep)
        wall = time.perf_counter() - t0
        main, work = self_cpu() - c0, _cpu_of_tree() - w0
    finally:
        client.close()
        cluster.close()
    return {"poll": "back-off 1 -> 16 s" if backoff else f"fixed {site_run.POLL_S} s",
            "workers": workers, "wall_s": round(wall, 2), "main_cpu_s": round(main, 3),
            "workers_cpu_s": round(work, 3),
            "main_cpu_share": round(main / wall, 4), "load": [l0, round(os.getloadavg()[0], 2)]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"
                                         / "dask_overhead.json"))
    ap.add_argument("--distributed-defaults", action="store_true")
    args = ap.parse_args()
    set_quiet(True)
    if args.distributed_defaults:
        site_run.LOCAL_CLUSTER_CONFIG = {}
    runs = []
    for backoff in (False, True):
        runs.append(one(args.seconds, args.workers, backoff))
        print(json.dumps(runs[-1]), flush=True)
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, shared", "runs": runs,
           "cluster_config": site_run.LOCAL_CLUSTER_CONFIG}
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
