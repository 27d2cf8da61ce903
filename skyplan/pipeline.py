"""The chain of steps in order, and `skyplan run`: rerun only what is stale.

A step is fresh when its manifest says its inputs, outputs, config sections and the skyplan
version are unchanged (see :meth:`skyplan.workspace.Workspace.is_fresh`). Since every
manifest records the digests of the files a step consumed, rerunning a step that changes
its outputs makes every downstream step stale, and editing one setting in
``WS/skyplan.yaml`` reruns exactly the steps that read that section and what follows them.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.ui import info
from skyplan.workspace import Workspace


@dataclass(frozen=True)
class Step:
    """One step of the chain: the module whose ``run(ws, cfg)`` performs it."""

    name: str
    module: str
    needs_gt: bool = False

    def manifest_name(self, ws: Workspace) -> str:
        return self.name

    def call(self, ws: Workspace, cfg: SkyplanConfig):
        return importlib.import_module(self.module).run(ws, cfg)


@dataclass(frozen=True)
class PlannerStep(Step):
    """The viewpoint stage: skyplan's planner, or the baseline pattern the workspace last used.

    `skyplan baseline WS --pattern P` and `skyplan viewpoints WS` both write viewpoints.json;
    whichever ran last owns the stage, so `run` never replaces a baseline plan by skyplan's.
    """

    def _baseline(self, ws: Workspace) -> dict | None:
        base = ws.read_manifest("baseline")
        if base is None:
            return None
        own = ws.read_manifest(self.name)
        if own is not None and own.get("finished_at", "") > base.get("finished_at", ""):
            return None
        return base

    def manifest_name(self, ws: Workspace) -> str:
        return "baseline" if self._baseline(ws) else self.name

    def call(self, ws: Workspace, cfg: SkyplanConfig):
        base = self._baseline(ws)
        if base is None:
            return super().call(ws, cfg)
        from skyplan.steps import baseline

        return baseline.run(ws, cfg, base["pattern"])


# The chain, in order. Only steps that exist are listed.
STEPS: list[Step] = [
    Step("scan", "skyplan.steps.scan", needs_gt=True),
]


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


def run_chain(ws: Workspace, start: str | None = None, stop: str | None = None,
              force: bool = False, on_step: Callable[[str], None] | None = None) -> RunReport:
    """Run the selected steps in order, skipping fresh ones unless ``force``."""
    cfg = ws.load_config()
    report = RunReport()
    has_gt = ws.gt_mesh.exists()
    for step in select(start, stop):
        if step.needs_gt and not has_gt:
            report.skipped.append(step.name)
            info(f"[dim]skip {step.name}: no ground truth in this workspace[/dim]")
            continue
        if not force and ws.is_fresh(step.manifest_name(ws), cfg):
            report.skipped.append(step.name)
            info(f"[dim]fresh {step.name}[/dim]")
            continue
        if on_step:
            on_step(step.name)
        t0 = time.time()
        step.call(ws, cfg)
        report.seconds[step.name] = round(time.time() - t0, 2)
        report.ran.append(step.name)
    return report
