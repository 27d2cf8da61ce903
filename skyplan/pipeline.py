"""The step table, and `skyplan run`: rerun only what is stale.

:data:`TABLE` is the one place that says, for every step, which config sections it reads and
which workspace artifacts it reads and writes (names of :class:`~skyplan.workspace.Workspace`
paths). Manifests record exactly those (:func:`record`), freshness compares exactly those, and
``tests/test_step_table.py`` runs every step with a config that records the sections it touches.

A step is fresh when its manifest says its inputs, outputs, config sections and the skyplan
version are unchanged (:func:`skyplan.manifest.is_fresh`). Since every manifest records the
digests of the files a step consumed, rerunning a step that changes its outputs makes every
downstream step stale, and editing one setting in ``WS/skyplan.yaml`` reruns exactly the steps
that read that section and what follows them.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skyplan import manifest
from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.logs import step_log
from skyplan.ui import activity, info
from skyplan.workspace import Workspace


@dataclass(frozen=True)
class Step:
    """One step: its module's ``run(ws, cfg, ...)`` performs it.

    ``sections`` are the config sections its outputs depend on (``seed`` is one); ``checks``
    those it only reads to refuse work up front (resource guards, the export gate), which
    cannot change its outputs and so do not make it stale. ``inputs`` and ``outputs`` name
    :class:`Workspace` paths. ``chain``: `skyplan run` runs it. ``alternatives`` name
    off-chain steps that write the same outputs (``baseline`` for ``viewpoints``,
    ``import-depth`` for ``scan``); whichever ran last owns the stage, so `run` never replaces
    a baseline plan by skyplan's or imported depth by a simulated scan. ``replay`` lists the
    manifest keys `run` passes back to ``run`` when it reruns the step (a baseline's
    ``pattern``); ``None``: `run` cannot rerun it (its inputs live outside the workspace).
    """

    name: str
    module: str
    sections: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    needs_gt: bool = False
    chain: bool = True
    alternatives: tuple[str, ...] = ()
    replay: tuple[str, ...] | None = ()
    checks: tuple[str, ...] = ()

    def input_paths(self, ws: Workspace) -> list[Path]:
        return [getattr(ws, a) for a in self.inputs]

    def output_paths(self, ws: Workspace) -> list[Path]:
        return [getattr(ws, a) for a in self.outputs]

    def provider(self, ws: Workspace) -> tuple[Step, dict | None]:
        """The step that last wrote this stage's outputs, and its manifest."""
        best, man = self, manifest.read_manifest(ws, self.name)
        for alt in self.alternatives:
            other = manifest.read_manifest(ws, alt)
            if other is not None and (man is None or
                                      other.get("finished_at", "") >= man.get("finished_at", "")):
                best, man = TABLE[alt], other
        return best, man

    def is_fresh(self, ws: Workspace, cfg: SkyplanConfig) -> bool:
        return manifest.is_fresh(ws, self.name, cfg, self.sections)


_VIEWS = ("viewpoints", "viewpoints_csv")
_VOXELS = ("tsdf", "surface", "voxel_mesh", "occupancy")
_SAFETY = ("drone", "fleet", "fuse", "planning", "routing", "scanner")
_SAFETY_FILES = ("routes", "assignment", "occupancy", "scan_dir", "gt_mesh", "scene_info")
_ALL: list[Step] = [
    Step("init", "skyplan.steps.init", ("seed", "fleet"), (),
         ("config_path", "gt_mesh", "gt_labels", "scene_info"), chain=False, replay=None),
    Step("scan", "skyplan.steps.scan",
         ("seed", "scanner", "drone", "scan", "camera", "planning", "fleet", "viewpoints"),
         inputs=("gt_mesh",),
         outputs=("scan_dir",), checks=("fuse",), needs_gt=True,
         alternatives=("import-depth", "explore")),
    Step("import-depth", "skyplan.steps.import_depth", ("scanner",), (), ("scan_dir",),
         chain=False, replay=None),
    Step("explore", "skyplan.steps.explore",
         ("seed", "scanner", "drone", "fleet", "explore", "fuse", "planning", "routing"),
         ("gt_mesh",), ("scan_dir",), needs_gt=True, chain=False),
    Step("fuse", "skyplan.steps.fuse", ("planning", "fuse", "scanner"), ("scan_dir",), _VOXELS),
    # reachability reads the fleet's airports and the settings of route's roadmap
    Step("viewpoints", "skyplan.steps.viewpoints",
         ("camera", "drone", "planning", "viewpoints", "seed", "fleet",
          "routing.takeoff_height_m", "routing.path_stride_voxels", "routing.path_max_nodes",
          "routing.check_step_m"),
         ("surface", "voxel_mesh", "occupancy"), (*_VIEWS, "plan_map", "plan_roadmap",
                                                 "plan_graph"),
         alternatives=("baseline",)),
    Step("baseline", "skyplan.steps.baseline", ("camera", "drone", "planning", "baseline"),
         ("occupancy", "voxel_mesh", "gt_mesh"), _VIEWS, chain=False, replay=("pattern",)),
    Step("coverage", "skyplan.steps.coverage",
         ("planning", "viewpoints", "seed", "camera", "drone"),
         ("viewpoints", "voxel_mesh", "occupancy", "gt_mesh", "gt_labels", "scene_info"),
         ("coverage_dir",)),
    Step("assign", "skyplan.steps.assign", ("drone", "fleet", "routing", "planning", "seed"),
         ("viewpoints",), ("assignment",)),
    # validation.json records the digests of what a safety verdict rests on (_SAFETY*)
    Step("route", "skyplan.steps.route", (*_SAFETY, "seed", "camera", "export"),
         ("viewpoints", *_SAFETY_FILES), ("routes", "validation", "plan_model")),
    Step("validate", "skyplan.steps.validate", _SAFETY, _SAFETY_FILES, ("validation",)),
    Step("export-missions", "skyplan.steps.export_missions",
         ("drone", "fleet", "geo", "export", "camera"), inputs=("routes", "validation"),
         outputs=("missions_dir",), checks=("fuse", "planning", "routing", "scanner")),
    Step("capture", "skyplan.steps.capture", ("camera", "geo", "capture", "drone"),
         ("routes", "gt_mesh", "scene_info"), ("images_dir",), needs_gt=True),
    Step("reconstruct", "skyplan.steps.reconstruct", ("reconstruct", "geo", "seed"),
         ("images_dir", "voxel_mesh"), ("sfm_dir",)),
    Step("evaluate", "skyplan.steps.evaluate", ("evaluate", "seed"),
         ("gt_mesh", "gt_labels", "scene_info", "sfm_points", "sfm_dense", "sfm_report",
          "coverage_report"),
         ("eval_report", "eval_histogram", "eval_error_cloud", "eval_error_png"), needs_gt=True),
    Step("report", "skyplan.steps.report", ("camera", "planning"), ("routes",),
         ("report", "plan_3d"), chain=False, replay=None),
    # sites: a large scene cut into blocks, each an ordinary workspace (docs/pipeline.md)
    Step("blocks", "skyplan.steps.blocks",
         ("seed", "blocks", "drone", "fleet", "scan", "scanner", "camera", "planning",
          "viewpoints", "fuse"), ("gt_mesh", "gt_labels"), ("blocks_index", "blocks_dir"),
         chain=False, replay=None),
    Step("schedule", "skyplan.steps.schedule", ("schedule", "drone"), ("blocks_index",),
         ("schedule", "schedule_gantt", "schedule_curve"), chain=False, replay=None),
    Step("gather", "skyplan.steps.gather", ("export", "geo", "drone", "fleet"),
         ("blocks_index", "blocks_dir"), ("viewpoints", "viewpoints_csv", "routes", "missions_dir"),
         chain=False, replay=None),
]
#: Every step by name (chain order first, then the off-chain ones where they fit).
TABLE: dict[str, Step] = {s.name: s for s in _ALL}
#: The chain `skyplan run` walks, in order.
STEPS: list[Step] = [s for s in _ALL if s.chain]


def record(ws: Workspace, step: str, cfg: SkyplanConfig, started: float,
           extra: dict[str, Any] | None = None, inputs: Iterable[Path] | None = None,
           outputs: Iterable[Path] | None = None) -> dict[str, Any]:
    """Write ``step``'s manifest with the sections, inputs and outputs the table declares.

    A step may pass the subset of its declared ``inputs``/``outputs`` it actually used this
    time (a baseline drawn from the ground truth reads no voxels); naming a path the table
    does not declare is a bug and refused.
    """
    s = TABLE[step]
    ins = s.input_paths(ws) if inputs is None else _declared(ws, s, "inputs", inputs)
    outs = s.output_paths(ws) if outputs is None else _declared(ws, s, "outputs", outputs)
    return manifest.write_manifest(ws, step, cfg, s.sections, ins, outs, started, extra)


def _declared(ws: Workspace, s: Step, group: str, paths: Iterable[Path]) -> list[Path]:
    allowed = [Path(p) for p in (s.input_paths(ws) if group == "inputs" else s.output_paths(ws))]
    paths = [Path(p) for p in paths]
    extra = [str(p) for p in paths if not any(p == a or p.is_relative_to(a) for a in allowed)]
    if extra:
        raise AssertionError(f"step table: {s.name} {group} do not declare {extra}")
    return paths


@dataclass
class RunReport:
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


def step_names() -> list[str]:
    return [s.name for s in STEPS]


def select(start: str | None, stop: str | None) -> list[Step]:
    names = step_names()
    for label, name in (("--from", start), ("--to", stop)):
        if name is not None and name not in names:
            raise InputError(f"unknown step '{name}'", label, f"use one of {', '.join(names)}")
    i = names.index(start) if start else 0
    j = names.index(stop) + 1 if stop else len(names)
    return STEPS[i:j]


def execute(step: str, ws: Workspace, cfg: SkyplanConfig, keep_log: bool = False,
            **kwargs: Any) -> Any:
    """Run one step (its module's ``run(ws, cfg=cfg, **kwargs)``) and return its result,
    logging to ``WS/logs/STEP.log`` (``keep_log``: left open for the command's summary) and
    showing its live status line on stderr."""
    mod = importlib.import_module(TABLE[step].module)
    with step_log(ws, step, keep=keep_log), activity(step):
        return mod.run(ws, cfg=cfg, **kwargs)


def rerun(stage: Step, ws: Workspace, cfg: SkyplanConfig) -> Any:
    """Rerun whichever step owns ``stage``, with the arguments its manifest recorded."""
    s, man = stage.provider(ws)
    if s.replay is None:
        raise InputError(f"the outputs of '{stage.name}' came from `skyplan {s.name}` and are "
                         "stale", str(ws.root), f"rerun `skyplan {s.name}` first")
    return execute(s.name, ws, cfg, **{k: (man or {})[k] for k in s.replay})


def run_chain(ws: Workspace, start: str | None = None, stop: str | None = None,
              force: bool = False, on_step: Callable[[str], None] | None = None) -> RunReport:
    """Run the selected steps in order, skipping fresh ones unless ``force``.

    A step that finds the plan unsafe (``validate``) raises, which stops the chain.
    """
    cfg = ws.load_config()
    report = RunReport()
    has_gt = ws.gt_mesh.exists()
    for stage in select(start, stop):
        owner = stage.provider(ws)[0]
        if stage.needs_gt and not has_gt and owner is stage:
            report.skipped.append(stage.name)
            info(f"[dim]skip {stage.name}: no ground truth in this workspace[/dim]")
            continue
        if not force and owner.is_fresh(ws, cfg):
            report.skipped.append(stage.name)
            info(f"[dim]fresh {stage.name}[/dim]")
            continue
        if on_step:
            on_step(stage.name)
        t0 = time.time()
        rerun(stage, ws, cfg)
        report.seconds[stage.name] = round(time.time() - t0, 2)
        report.ran.append(stage.name)
    return report


def table_markdown() -> str:
    """The step table as Markdown (docs/pipeline.md shows it; a test keeps them equal)."""
    rows = ["| step | in `run` | config sections (+ only checked) | reads | writes |",
            "|---|---|---|---|---|"]
    ws = Workspace(".")
    for s in TABLE.values():
        where = "yes" if s.chain else (f"alternative of {_owner(s.name)}" if _owner(s.name)
                                       else "no")
        if s.replay:
            where += f" (rerun with its {', '.join(s.replay)})"

        def files(attrs: tuple[str, ...]) -> str:
            folder = ("_dir", "_model")
            return ", ".join(f"`{ws.rel(getattr(ws, a))}{'/' if a.endswith(folder) else ''}`"
                             for a in attrs) or "—"

        sections = ", ".join(s.sections) or "—"
        if s.checks:
            sections += f" (+ {', '.join(s.checks)})"
        rows.append(f"| {s.name} | {where} | {sections} | "
                    f"{files(s.inputs)} | {files(s.outputs)} |")
    return "\n".join(rows) + "\n"


def _owner(alt: str) -> str | None:
    return next((s.name for s in STEPS if alt in s.alternatives), None)
