"""`skyplan validate`: independent safety check of ``routes.json`` against the voxel map.

The checks are :func:`skyplan.geometry.safety.check_routes` (each violation has a ``kind``:
nan, endpoint, clearance, altitude, gimbal, battery, coverage); the verdict, with the digests
of everything it rests on, is written by :mod:`skyplan.verdict`, whose
:func:`~skyplan.verdict.require_validated` is the export gate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from skyplan.config import SkyplanConfig
from skyplan.errors import SafetyError
from skyplan.geometry.safety import check_routes, violation_summary
from skyplan.pipeline import record
from skyplan.verdict import write_validation
from skyplan.workspace import Workspace


@dataclass
class ValidateResult:
    ok: bool
    violations: list[dict]
    checked: dict
    path: Path


def run(ws: Workspace, cfg: SkyplanConfig) -> ValidateResult:
    """Check ``WS/routes.json`` and write ``WS/validation.json`` (also when violations exist);
    a plan with violations then raises :class:`SafetyError` (which stops `skyplan run`)."""
    started = time.time()
    vm = ws.load_voxel_map()
    routes = ws.load_routes()
    ids = None
    inputs = [ws.routes, ws.occupancy]
    if ws.assignment.exists():
        asg = ws.load_assignment()
        ids = [i for d in asg.drones for i in d.viewpoint_ids]
        inputs.append(ws.assignment)
    viol = check_routes(routes, vm, cfg, ids)
    rep = write_validation(ws, cfg, routes, viol)
    record(ws, "validate", cfg, started, extra={"ok": rep["ok"]})
    if not rep["ok"]:
        raise SafetyError(violation_summary(viol), str(ws.validation),
                          "do not fly this plan; rerun `skyplan route`")
    return ValidateResult(ok=True, violations=viol, checked=rep["checked"], path=ws.validation)
