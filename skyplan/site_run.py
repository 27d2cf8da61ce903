"""`skyplan run WS --blocks`: every block's chain as tasks on a dask.distributed cluster.

Per block, the selected steps are cut into the paper's three pipeline stages (§4.1): stage 1
explores and plans (scan … export-missions), stage 2 captures, stage 3 reconstructs and
evaluates. Each stage of a block is one task taking and returning only paths and step
names; a block's stage s depends on its stage s − 1, and earlier blocks get higher priority,
so the cluster works through the site in pipeline order (block i + 1 explores while block i
captures). A task runs :func:`skyplan.pipeline.run_chain` on the block's workspace, so fresh
steps are skipped through their manifests: a rerun redoes only stale blocks, and a task that
is retried after its worker died redoes just the interrupted step (outputs are written
atomically; the dead process's temporary files are removed first) and gives identical files.
When every block's stage 1 is done, the site result is gathered (:mod:`skyplan.steps.gather`).

Workers must share the workspace's filesystem (one machine, NFS, or a shared volume on an
HPC or Kubernetes cluster) and be able to import skyplan.
"""

from __future__ import annotations

import logging
import os
import resource
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from skyplan.errors import InputError, SkyplanError
from skyplan.fileio import forget_reads
from skyplan.formats.blocks import read_blocks
from skyplan.pipeline import select, step_names
from skyplan.ui import info
from skyplan.workspace import Workspace

STAGE_STEPS = (
    ("explore", ("scan", "fuse", "viewpoints", "coverage", "assign", "route", "validate",
                 "export-missions")),
    ("capture", ("capture",)),
    ("reconstruct", ("reconstruct", "evaluate")),
)
POLL_S = 1.0       # progress poll after a change ...
POLL_MAX_S = 16.0  # ... doubling up to this while nothing changes


def stages(start: str | None, stop: str | None) -> list[tuple[str, str, str]]:
    """(stage, first step, last step) of every pipeline stage the selection touches."""
    chosen = {s.name for s in select(start, stop)}
    out = []
    for stage, steps in STAGE_STEPS:
        mine = [s for s in steps if s in chosen]
        if mine:
            out.append((stage, mine[0], mine[-1]))
    return out


def _clean_temps(root: Path) -> None:
    """Remove temporary files a killed process left (``.NAME.*.tmp``, see workspace)."""
    for p in sorted(root.rglob(".*.tmp"), reverse=True):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def block_task(root: str, first: str, last: str, force: bool = False, _after=None) -> dict:
    """Run one stage of one block (a Dask task): steps ``first`` .. ``last`` of its chain."""
    from skyplan.pipeline import run_chain
    from skyplan.ui import set_quiet

    set_quiet(True)
    ws = Workspace(root)
    _clean_temps(ws.root)
    try:
        rep = run_chain(ws, first, last, force=force)
    finally:  # a worker runs many blocks: the next one needs none of this block's reads
        forget_reads()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    return {"root": root, "ran": rep.ran, "skipped": rep.skipped, "pid": os.getpid(),
            "peak_rss_mib": round(peak, 1)}


@dataclass
class SiteRunReport:
    blocks: int
    done: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    ran: dict[str, list[str]] = field(default_factory=dict)
    gathered: bool = False
    seconds: float = 0.0
    peak_rss_mib: dict[int, float] = field(default_factory=dict)  # per worker process


THREAD_VARS = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "MKL_NUM_THREADS",
               "OPENBLAS_NUM_THREADS")


def worker_env(workers: int, cores: int | None = None) -> dict[str, str]:
    """Thread counts of each local worker process: its share of the cores, cores // workers
    (at least 1), so that N workers' compiled kernels (numba, Open3D's OpenMP loops, BLAS)
    run N x that many threads, not N x cores; a variable already set in the environment is
    passed on as it is."""
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
    share = str(max(1, int(cores) // max(1, int(workers))))
    return {k: os.environ.get(k, share) for k in THREAD_VARS}


# The local cluster's background work, slowed to what skyplan needs (no dashboard is served):
# the event-loop watchdog (20 ms), the statistical profiler (10 ms), the nanny's memory check
# (100 ms) and the system monitor (500 ms) cost an idle one-worker cluster ~10 % of a core
# (4.5 % in this process, 5 % in the worker), ~2 % with these (benchmarks/dask_overhead.py)
LOCAL_CLUSTER_CONFIG = {
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}


def _client(workers: int | None, scheduler: str | None):
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as err:
            raise InputError(f"cannot reach the Dask scheduler ({err})", scheduler,
                             "start one with `dask scheduler` or check the address") from err
    # the engine's own log lines (a failed task's traceback, shutdown notices) stay out of
    # the user's terminal: failures are reported once, as one line, by run_site
    with dask.config.set(LOCAL_CLUSTER_CONFIG):  # read as the servers start (the nannies
        # keep a copy for the workers they start or restart)
        cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.CRITICAL,
                               env=worker_env(workers or 1))
    return Client(cluster), cluster


def run_site(ws: Workspace, start: str | None = None, stop: str | None = None,
             workers: int | None = None, scheduler: str | None = None,
             force: bool = False, only: list[str] | None = None) -> SiteRunReport:
    """Run the selected steps on every block of the site ``ws`` (or the blocks ``only``)
    through Dask."""
    t0 = time.time()
    cfg = ws.load_config()
    if not ws.blocks_index.exists():
        raise InputError("this workspace has no blocks", str(ws.blocks_index),
                         "run `skyplan blocks WS` first")
    sb = read_blocks(ws.blocks_index)
    todo = sb.blocks if only is None else [sb.get(b) for b in only]
    plan = stages(start, stop)
    client, cluster = _client(workers, scheduler)
    rep = SiteRunReport(blocks=len(todo))
    try:
        last_of: dict[str, object] = {}
        stage_of: dict[object, tuple[str, str]] = {}
        n = len(todo)
        token = uuid.uuid4().hex[:8]  # task names only; never part of any output
        for k, b in enumerate(todo):
            root = str(ws.block(b.id).root.resolve())
            prev = None
            for j, (stage, first, last) in enumerate(plan):
                fut = client.submit(block_task, root, first, last, force, prev,
                                    key=f"{stage}-{b.id}-{token}",
                                    priority=(n - k) * len(plan) - j, pure=False, retries=0)
                stage_of[fut] = (b.id, stage)
                prev = fut
            last_of[b.id] = prev
        _watch(client, stage_of, last_of, rep)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if rep.failed:
        first = next(iter(rep.failed.items()))
        raise SkyplanError(f"{len(rep.failed)} of {n} blocks failed (first: {first[0]}: "
                           f"{first[1]})", str(ws.blocks_dir),
                           "fix the block and rerun `skyplan run WS --blocks` (done blocks "
                           "are skipped)")
    names = step_names()
    if only is None and names.index(select(start, stop)[-1].name) >= names.index(
            "export-missions"):
        from skyplan.steps import gather

        gather.run(ws, cfg)
        rep.gathered = True
    rep.seconds = round(time.time() - t0, 2)
    return rep


def _executing(client) -> set[str]:
    """Keys executing on any worker (not merely queued there); dead workers are skipped."""

    def _worker_executing(dask_worker) -> list[str]:  # sent by value: any skyplan on workers
        return [str(ts.key) for ts in dask_worker.state.executing]

    try:
        per = client.run(_worker_executing, on_error="ignore")
    except (OSError, TimeoutError):
        return set()
    return {k for keys in per.values() if isinstance(keys, list) for k in keys}


def _watch(client, stage_of: dict, last_of: dict, rep: SiteRunReport) -> None:
    """Wait for every task, showing blocks done / running / failed as they change.

    A finished task is seen at once (the wait returns on it); which blocks are *running* is
    asked of the workers after each change and then at a period doubling from ``POLL_S`` to
    ``POLL_MAX_S`` while nothing changes (a task starts when an earlier one ends)."""
    from distributed import wait

    pending = set(stage_of)
    shown = None
    period = POLL_S
    while pending:
        try:
            res = wait(list(pending), timeout=period, return_when="FIRST_COMPLETED")
            done, pending = set(res.done), set(res.not_done)
        except TimeoutError:
            done = set()
        for fut in sorted(done, key=lambda f: stage_of[f]):
            bid, stage = stage_of[fut]
            if fut.status == "error":
                err = fut.exception()
                msg = (err.line() if isinstance(err, SkyplanError)
                       else f"{type(err).__name__}: {err}")
                rep.failed.setdefault(bid, f"{stage}: {msg}")
            elif fut.status == "finished":
                out = fut.result()
                rep.ran.setdefault(bid, []).extend(out["ran"])
                rep.peak_rss_mib[out["pid"]] = max(rep.peak_rss_mib.get(out["pid"], 0.0),
                                                   out["peak_rss_mib"])
                if last_of[bid] is fut:
                    rep.done.append(bid)
        executing = _executing(client)
        running = sorted({stage_of[f][0] for f in pending if f.key in executing})
        state = (len(rep.done), len(running), len(rep.failed))
        period = POLL_S if done or state != shown else min(2 * period, POLL_MAX_S)
        if state != shown:
            shown = state
            info(f"blocks: {state[0]} done, {state[1]} running, {state[2]} failed, of "
                 f"{len(last_of)}" + (f" (running: {', '.join(running)})" if running else ""))
