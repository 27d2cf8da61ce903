"""`skyplan explore`: the fleet explores the unknown scene online and writes ``WS/scan/``.

A provider of the scan stage (like `import-depth`). The ground truth is used only to render
what the scanning balls' sensors see — six 90-degree cube faces of z-depth per sensing
position with the stereo noise model, exactly as `skyplan scan` — and is handed to the
planner (:func:`skyplan.geometry.frontier.explore`) as a ``sense(position, heading)``
callback, never as geometry. Writes, in one atomic swap, the frames in the ``scan/`` form
(``fuse`` reads them unchanged) plus ``exploration.json`` (flown paths, coverage over time)
and ``exploration.png``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.exploration import write_exploration
from skyplan.formats.scan import NO_RETURN, DepthFrame, ScanSet, write_depth_png, write_scan_index
from skyplan.geometry import stereo
from skyplan.geometry.flight import resolve_fleet
from skyplan.geometry.frontier import ExplorationResult, Frames, SenseFn, explore
from skyplan.geometry.raycast import DepthRenderer, cube_face_K, cube_face_poses
from skyplan.pipeline import record as record_step
from skyplan.sites import check_one_workspace
from skyplan.workspace import Workspace, atomic_dir, atomic_path


@dataclass
class ExploreResult:
    frames: int
    senses: int
    legs: int
    length_m: float
    makespan_s: float
    makespan_batteries: float
    observed_surface_m2: float
    unknown_fraction: float
    stops: dict[str, str]


def block_of(cfg: SkyplanConfig, object_bounds: tuple[np.ndarray, np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray]:
    """The block to explore: ``explore.region_*`` or the footprint box with the margins."""
    ex = cfg.explore
    if ex.region_min_m is not None:
        return np.asarray(ex.region_min_m, float), np.asarray(ex.region_max_m, float)
    lo, hi = (np.asarray(b, float) for b in object_bounds)
    m = np.array([ex.margin_m, ex.margin_m, 0.0])
    top = min(hi[2] + ex.ceiling_margin_m, cfg.drone.max_altitude_m)
    return lo - m, np.array([hi[0] + ex.margin_m, hi[1] + ex.margin_m, top])


class SimulatedRig:
    """The simulated scanning ball: renders, adds stereo noise, writes every frame it takes."""

    def __init__(self, renderer: DepthRenderer, cfg: SkyplanConfig, folder, measure=None):
        self.renderer, self.cfg, self.folder = renderer, cfg, folder
        self.measure = measure or (lambda T, z, rng: stereo.simulate(z, cfg.scanner, rng))
        self.res = cfg.scanner.face_resolution_px
        self.K = cube_face_K(self.res)
        self.frames: list[DepthFrame] = []
        self.positions: list[np.ndarray] = []
        self.valid = 0

    def sense(self, position: np.ndarray, heading: float) -> Frames:
        i = len(self.positions)
        T = cube_face_poses(position, heading)
        z, _ = self.renderer.render(self.K, T, self.res, self.res)
        depth, no_ret = self.measure(T, z, np.random.default_rng([self.cfg.seed, i]))
        self.valid += int((depth > 0).sum())
        for k in range(len(T)):
            idx = len(self.frames)
            name = f"depth/{idx:06d}.png"
            write_depth_png(self.folder / name, depth[k], 1000.0, no_return=no_ret[k])
            self.frames.append(DepthFrame(index=idx, depth_file=name, width=self.res,
                                          height=self.res, K=self.K, world_T_cam=T[k],
                                          rig_pose=i))
        self.positions.append(np.asarray(position, float))
        return Frames(depth=depth, no_return=no_ret, K=self.K, world_T_cam=T)


def record(res: ExplorationResult, cfg: SkyplanConfig) -> dict:
    """The ``exploration.json`` content of a finished exploration."""
    drones = []
    for r in res.drones:
        dur = r.clock_s
        drones.append({"id": r.spec.id, "airport": [float(x) for x in r.spec.airport],
                       "path": np.asarray(r.path), "length_m": round(r.length_m, 3),
                       "duration_s": round(dur, 2),
                       "batteries": round(dur / r.spec.budget_full_s, 4),
                       "senses": r.senses, "tasks": r.tasks, "stop": r.stop})
    makespan = max(d["duration_s"] for d in drones)
    return {"block": {"min": np.round(res.block[0], 3).tolist(),
                      "max": np.round(res.block[1], 3).tolist()},
            "region": {"min": np.round(res.region[0], 3).tolist(),
                       "max": np.round(res.region[1], 3).tolist()},
            "voxel_m": cfg.explore.voxel_m, "drones": drones,
            "length_m": round(sum(d["length_m"] for d in drones), 3),
            "makespan_s": makespan,
            "makespan_batteries": max(d["batteries"] for d in drones),
            "legs": res.legs, "senses": sum(d["senses"] for d in drones),
            "timeline": res.timeline, "final": res.final}


def plot(data: dict, path) -> None:
    """Observed surface and unknown share over time, and the flown paths from above."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tl = data["timeline"]
    t = np.array([e["elapsed_s"] for e in tl]) / 60.0
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a1.plot(t, [e["observed_surface_m2"] for e in tl], label="observed surface (m²)")
    a1.set_xlabel("elapsed time (min, latest drone)")
    a1.set_ylabel("observed surface (m²)")
    b = a1.twinx()
    b.plot(t, [e["unknown_fraction"] for e in tl], "C1--", label="unknown share of block")
    b.set_ylabel("unknown share of block")
    a1.set_title("Exploration progress")
    a1.grid(alpha=0.3)
    for i, d in enumerate(data["drones"]):
        p = np.asarray(d["path"])
        a2.plot(p[:, 0], p[:, 1], f"C{i}-", lw=1, label=f"{d['id']} {d['length_m']:.0f} m")
        a2.plot(p[0, 0], p[0, 1], f"C{i}^")
    lo, hi = data["block"]["min"], data["block"]["max"]
    a2.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], "k:",
            lw=0.8, label="block")
    a2.set_aspect("equal")
    a2.set_xlabel("east (m)")
    a2.set_ylabel("north (m)")
    a2.set_title("Flown paths")
    a2.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png", metadata={"Software": None})
    plt.close(fig)


def run_with(sense_rig: SimulatedRig, cfg: SkyplanConfig, bounds) -> ExplorationResult:
    sense: SenseFn = sense_rig.sense
    return explore(sense, resolve_fleet(cfg), block_of(cfg, bounds), cfg)


def run(ws: Workspace, cfg: SkyplanConfig | None = None) -> ExploreResult:
    """Explore the workspace's scene with the fleet into ``WS/scan/``."""
    from skyplan.scenes import load_scene

    started = time.time()
    cfg = cfg or ws.load_config()
    scene = load_scene(ws)
    check_one_workspace(*scene.object_bounds(), cfg, str(ws.gt_mesh))
    renderer = DepthRenderer(scene.vertices, scene.triangles)
    measure = stereo.depth_sensor(scene, cfg.scanner)
    bounds = scene.object_bounds()
    del scene  # the planner gets the sensor, not the scene
    with atomic_dir(ws.scan_dir) as tmp:
        (tmp / "depth").mkdir()
        rig = SimulatedRig(renderer, cfg, tmp, measure)
        res = run_with(rig, cfg, bounds)
        if rig.valid == 0:
            raise InputError("the exploration saw no surface at all (zero valid pixels)",
                             str(ws.gt_mesh), "check the block, the airports and the scanner "
                             "ranges")
        write_scan_index(ScanSet(root=tmp, frames=rig.frames, depth_scale=1000.0,
                                 max_depth_m=cfg.scanner.max_range_m, no_return_value=NO_RETURN,
                                 rig_poses=np.asarray(rig.positions)))
        data = record(res, cfg)
        write_exploration(tmp / ws.exploration.name, data)
        plot(data, tmp / ws.exploration_plot.name)
    out = ExploreResult(frames=len(rig.frames), senses=len(rig.positions), legs=res.legs,
                        length_m=data["length_m"], makespan_s=data["makespan_s"],
                        makespan_batteries=data["makespan_batteries"],
                        observed_surface_m2=res.final["observed_surface_m2"],
                        unknown_fraction=res.final["unknown_fraction"],
                        stops={d["id"]: d["stop"] for d in data["drones"]})
    record_step(ws, "explore", cfg, started,
                extra={"frames": out.frames, "senses": out.senses, "legs": out.legs,
                             "length_m": out.length_m, "makespan_s": out.makespan_s})
    return out
