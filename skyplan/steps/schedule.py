"""`skyplan schedule`: the site's three-stage pipeline timeline (paper §4.2, Fig. 5b, eq. 11,
§5.3 and Fig. 10a).

Per block, from its workspace where the steps have run, else from ``blocks.json``'s
estimates:

- stage 1, exploration: the scan's path length (scan manifest) at cruise speed plus one
  take-off and landing;
- stage 2, capture with N drones: the block's routed work ``W`` (sum of every drone's
  total time, swaps included) shared by N, times the planned routes' own imbalance
  (makespan / (W / D) with D the drones planned), so N = D gives the routed makespan;
- stage 3, reconstruction: photos × ``schedule.recon_s_per_photo`` (a per-photo cost measured
  on the reconstruct step); the photos are the block's own viewpoints (``WS/viewpoints.json``
  after `skyplan gather`), else every viewpoint its routes visit.

The timeline is simulated for N = 1 .. ``schedule.n_max``; N is chosen as the smallest beyond
which more drones shorten the total by at most ``schedule.min_gain``. Writes
``WS/schedule.json``, the Gantt chart ``WS/schedule_gantt.png`` and ``WS/schedule_n.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from skyplan import timeline
from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.blocks import read_blocks
from skyplan.manifest import read_manifest
from skyplan.pipeline import record
from skyplan.workspace import Workspace, atomic_path, read_json, write_json

STEP = "schedule"
STAGES = ("explore", "capture", "reconstruct")


@dataclass
class BlockTimes:
    id: str
    explore_s: float
    work_s: float  # capture work of all drones together
    imbalance: float  # routed makespan / (work / drones planned)
    photos: int
    source: dict[str, str]

    def capture_s(self, n: int) -> float:
        return self.imbalance * self.work_s / n


def block_times(ws: Workspace, cfg: SkyplanConfig, gathered: dict[str, int] | None
                ) -> list[BlockTimes]:
    """Stage inputs of every block of the site (measured where the block has run)."""
    sb = read_blocks(ws.blocks_index)
    dr = cfg.drone
    out = []
    for b in sb.blocks:
        bws = ws.block(b.id)
        src = {}
        man = read_manifest(bws, "scan")
        if man is not None and "path_length_m" in man:
            t1 = float(man["path_length_m"]) / dr.speed_mps + dr.takeoff_landing_s
            src["explore"] = "scan"
        else:
            t1 = b.stage1_s
            src["explore"] = "estimate"
        if bws.routes.exists():
            routes = bws.load_routes()
            totals = [d.total_time_s for d in routes.drones if d.sorties]
            work = float(sum(totals))
            imb = max(totals) / (work / len(totals)) if work > 0 else 1.0
            visits = {w.viewpoint_id for d in routes.drones for s in d.sorties
                      for w in s.waypoints if w.viewpoint_id is not None}
            photos = len(visits)
            src["capture"] = "routes"
        else:
            work, imb = b.stage2_s * sb.capture_drones, 1.0
            pl = cfg.planning
            d = min(cfg.camera.distance_for_gsd(pl.gsd_m), cfg.viewpoints.max_distance_m)
            step = cfg.camera.footprint_m(d)[1] * (1 - pl.overlap_front)
            photos = int(round(max(0.0, work - sb.capture_drones * dr.takeoff_landing_s)
                               / (dr.capture_s + step / dr.speed_mps)))
            src["capture"] = "estimate"
        if gathered is not None and b.id in gathered:
            photos = gathered[b.id]
            src["photos"] = "gathered viewpoints"
        else:
            src["photos"] = src["capture"]
        out.append(BlockTimes(b.id, t1, work, imb, photos, src))
    return out


def _r(x: float) -> float:
    return round(float(x), 2)


@dataclass
class ScheduleResult:
    n: int
    t_total_s: float
    t_eq11_s: float
    curve: list[tuple[int, float, float]]


def run(ws: Workspace, cfg: SkyplanConfig | None = None, n: int | None = None
        ) -> ScheduleResult:
    """Compute and write the site's schedule (``n`` forces the number of capture drones)."""
    started = time.time()
    cfg = cfg or ws.load_config()
    sc = cfg.schedule
    if not ws.blocks_index.exists():
        raise InputError("this workspace has no blocks", str(ws.blocks_index),
                         "run `skyplan blocks WS` first")
    gathered = None
    if ws.viewpoints.exists():
        meta = read_json(ws.viewpoints, "site viewpoints").get("meta", {})
        if "per_block" in meta:
            gathered = {k: int(v) for k, v in meta["per_block"].items()}
    bt = block_times(ws, cfg, gathered)
    t1 = np.array([b.explore_s for b in bt])
    t3 = np.array([b.photos * sc.recon_s_per_photo for b in bt])

    def t2(k: int) -> np.ndarray:
        return np.array([b.capture_s(k) for b in bt])

    cur = timeline.curve(t1, t2, t3, sc.n_max)
    chosen = timeline.choose_n([c[1] for c in cur], sc.min_gain)
    if n is not None:
        if not 1 <= n <= sc.n_max:
            raise InputError(f"--drones {n} is outside 1..{sc.n_max}", "--drones",
                             "pick N within schedule.n_max")
        chosen = n
    t = np.column_stack([t1, t2(chosen), t3])
    start, end = timeline.simulate(t)
    drones = {"explore": ["explorer"], "capture": [f"capture-{k + 1}" for k in range(chosen)],
              "reconstruct": ["server"]}
    blocks = [{"id": b.id, "photos": int(b.photos), "source": b.source,
               "stages": {s: {"start_s": _r(start[i, j]), "end_s": _r(end[i, j]),
                              "duration_s": _r(t[i, j]), "drones": drones[s]}
                          for j, s in enumerate(STAGES)}} for i, b in enumerate(bt)]
    t1_n = cur[0][1]
    data = {
        "format": "skyplan-schedule", "version": 1, "stages": list(STAGES),
        "n_blocks": len(bt), "p_num": timeline.P_NUM,
        "capture_drones": chosen, "chosen_by": "forced" if n is not None else "auto",
        "min_gain": sc.min_gain, "recon_s_per_photo": sc.recon_s_per_photo,
        "t_total_s": _r(end[-1, -1]), "t_eq11_s": _r(timeline.eq11(t)),
        "t_p_max_s": _r(t.max()), "sequential_s": _r(t.sum()),
        "ratio_to_n1": round(float(end[-1, -1]) / t1_n, 4) if t1_n > 0 else None,
        "curve": [{"n": k, "t_total_s": _r(a), "t_eq11_s": _r(e),
                   "ratio_to_n1": round(a / t1_n, 4) if t1_n > 0 else None}
                  for k, a, e in cur],
        "blocks": blocks,
    }
    write_json(ws.schedule, data)
    plot_gantt(data, ws.schedule_gantt)
    plot_curve(data, ws.schedule_curve)
    record(ws, STEP, cfg, started)
    return ScheduleResult(n=chosen, t_total_s=float(end[-1, -1]), t_eq11_s=timeline.eq11(t),
                          curve=cur)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})


def plot_gantt(data: dict, path) -> None:
    """Fig. 5b: one row per stage, one bar per block."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 2.8))
    cmap = plt.get_cmap("tab20")
    for i, b in enumerate(data["blocks"]):
        for j, s in enumerate(STAGES):
            st = b["stages"][s]
            ax.barh(2 - j, (st["end_s"] - st["start_s"]) / 60, left=st["start_s"] / 60,
                    color=cmap(i % 20), edgecolor="k", linewidth=0.4)
            if len(data["blocks"]) <= 24:
                ax.text((st["start_s"] + st["end_s"]) / 120, 2 - j, b["id"], ha="center",
                        va="center", fontsize=6)
    ax.set_yticks([2, 1, 0], [f"P1 {STAGES[0]}", f"P2 {STAGES[1]} (N={data['capture_drones']})",
                              f"P3 {STAGES[2]}"])
    ax.set_xlabel("time (min)")
    ax.set_title(f"{data['n_blocks']} blocks: T_total {data['t_total_s'] / 60:.1f} min "
                 f"(eq. 11: {data['t_eq11_s'] / 60:.1f} min)")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_curve(data: dict, path) -> None:
    """Fig. 10a: total time against the number of capture drones."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ns = [c["n"] for c in data["curve"]]
    ax.plot(ns, [c["t_total_s"] / 60 for c in data["curve"]], "o-", label="simulated timeline")
    ax.plot(ns, [c["t_eq11_s"] / 60 for c in data["curve"]], "s--", label="eq. 11")
    ax.axvline(data["capture_drones"], color="gray", linestyle=":",
               label=f"chosen N = {data['capture_drones']}")
    ax.set_xlabel("capture drones N")
    ax.set_ylabel("T_total (min)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
