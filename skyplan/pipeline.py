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
from skyplan.errors import InputError, SafetyError
from skyplan.ui import info
from skyplan.workspace import Workspace


@dataclass(frozen=True)
class Step:
    """One stage of the chain: the module whose ``run(ws, cfg)`` performs it.

    ``alternatives`` name other steps that write the same outputs (``baseline`` for
    ``viewpoints``, ``import-depth`` and ``explore`` for ``scan``); whichever of them ran last
    owns the stage, so `run` never replaces a baseline plan by skyplan's or imported depth or an
    exploration by a simulated scan (a stale exploration is explored again).
    """

    name: str
    module: str
    needs_gt: bool = False
    alternatives: tuple[str, ...] = ()

    def provider(self, ws: Workspace) -> tuple[str, dict | None]:
        """The step that last wrote this stage's outputs, and its manifest."""
        best, man = self.name, ws.read_manifest(self.name)
        for alt in self.alternatives:
            other = ws.read_manifest(alt)
            if other is not None and (man is None or
                                      other.get("finished_at", "") >= man.get("finished_at", "")):
                best, man = alt, other
        return best, man

    def manifest_name(self, ws: Workspace) -> str:
        return self.provider(ws)[0]

    def call(self, ws: Workspace, cfg: SkyplanConfig):
        name, man = self.provider(ws)
        if name == "baseline":
            from skyplan.steps import baseline

            return baseline.run(ws, cfg, man["pattern"])
        if name == "explore":  # simulated like scan: rerun when stale
            from skyplan.steps import explore

            return explore.run(ws, cfg)
        if name != self.name:
            raise InputError(f"the outputs of '{self.name}' came from `skyplan {name}` and are "
                             "stale", str(ws.root), f"rerun `skyplan {name}` first")
        return importlib.import_module(self.module).run(ws, cfg)


# The chain, in order. Only steps that exist are listed.
STEPS: list[Step] = [
    Step("scan", "skyplan.steps.scan", needs_gt=True, alternatives=("import-depth", "explore")),
    Step("fuse", "skyplan.steps.fuse"),
    Step("viewpoints", "skyplan.steps.viewpoints", alternatives=("baseline",)),
    Step("coverage", "skyplan.steps.coverage"),
    Step("assign", "skyplan.steps.assign"),
    Step("route", "skyplan.steps.route"),
    Step("validate", "skyplan.steps.validate"),
    Step("export-missions", "skyplan.steps.export_missions"),
    Step("capture", "skyplan.steps.capture", needs_gt=True),
    Step("reconstruct", "skyplan.steps.reconstruct"),
    Step("evaluate", "skyplan.steps.evaluate", needs_gt=True),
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
        if step.needs_gt and not has_gt and step.manifest_name(ws) == step.name:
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
        res = step.call(ws, cfg)
        if getattr(res, "ok", True) is False:
            raise SafetyError(f"step '{step.name}' found the plan unsafe", str(ws.root),
                              f"see {step.name}'s report in the workspace and fix the plan")
        report.seconds[step.name] = round(time.time() - t0, 2)
        report.ran.append(step.name)
    return report
