"""``validation.json``: the safety verdict with its *basis*, and the export gate.

The verdict records the SHA-256 of every file it depended on (routes, assignment, occupancy
map, the scan it was fused from, the scene) and the config sections that shape the check or
the map. :func:`require_validated` — the export gate, used by every step that consumes a
safety result — re-checks all of them and refuses with one line naming the first thing that
changed. The check itself is :func:`skyplan.geometry.safety.check_routes`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError, SafetyError
from skyplan.formats.routes import Routes, routes_to_dict
from skyplan.geometry.safety import checked_counts, violation_summary
from skyplan.workspace import Workspace, atomic_path, file_digest, json_text, read_json, write_json

# config sections that shape the check (drone, fleet, routing) or the map it checks against
BASIS_SECTIONS = ("drone", "fleet", "fuse", "planning", "routing", "scanner")


def _basis_files(ws: Workspace) -> list[Path]:
    """Every file or folder a safety verdict depends on (absent ones are recorded as null)."""
    return [ws.routes, ws.assignment, ws.occupancy, ws.scan_dir, ws.gt_mesh, ws.scene_info]


def safety_basis(ws: Workspace, cfg: SkyplanConfig, routes_bytes: bytes | None = None) -> dict:
    """Digests of the inputs and config sections a validation of ``ws`` depends on
    (``routes_bytes``: the routes about to be written, instead of the file on disk)."""
    files = {ws.rel(p): file_digest(p) if p.exists() else None for p in _basis_files(ws)}
    if routes_bytes is not None:
        files[ws.rel(ws.routes)] = hashlib.sha256(routes_bytes).hexdigest()
    return {"files": files,
            "config": {k: getattr(cfg, k).model_dump(mode="json") for k in BASIS_SECTIONS}}


def validation_report(routes_bytes: bytes, routes: Routes, violations: list[dict],
                      basis: dict | None = None) -> dict:
    rep = {"format": "skyplan-validation", "version": 1, "ok": not violations,
           "routes_sha256": hashlib.sha256(routes_bytes).hexdigest(),
           "checked": checked_counts(routes), "violations": violations}
    if basis is not None:
        rep["basis"] = basis
    return rep


def write_validation(ws: Workspace, cfg: SkyplanConfig, routes: Routes,
                     violations: list[dict]) -> dict:
    """Write ``validation.json`` for the current ``routes.json`` with its basis."""
    rep = validation_report(ws.routes.read_bytes(), routes, violations, safety_basis(ws, cfg))
    write_json(ws.validation, rep)
    return rep


def write_routes_validated(ws: Workspace, cfg: SkyplanConfig, routes: Routes) -> None:
    """Write ``routes.json`` and its (clean) ``validation.json`` as a pair: both are complete
    in temporary files before either is renamed into place, so a full disk or a crash never
    leaves new routes beside an old verdict (a kill between the two renames leaves a verdict
    whose routes digest does not match, which the export gate refuses)."""
    text = json_text(routes_to_dict(routes)).encode()
    rep = validation_report(text, routes, [], safety_basis(ws, cfg, routes_bytes=text))
    with atomic_path(ws.routes) as t_routes, atomic_path(ws.validation) as t_val:
        t_routes.write_bytes(text)
        t_val.write_text(json_text(rep))


def _first_change(old, new, key: str) -> str | None:
    """Dotted name of the first differing config key (None when equal)."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            diff = _first_change(old.get(k), new.get(k), f"{key}.{k}")
            if diff:
                return diff
        return None
    if old != new:
        return f"{key} ({json.dumps(old)} -> {json.dumps(new)})"
    return None


def require_validated(ws: Workspace, cfg: SkyplanConfig) -> None:
    """The export gate: refuse (SafetyError, one line) unless ``validation.json`` is ok and
    every file and config section it depended on is unchanged."""
    fix = "run `skyplan validate WS` (after `skyplan route`) first"
    where = str(ws.validation)
    if not ws.validation.exists():
        raise SafetyError("routes have not been validated (no validation.json)", where, fix)
    try:
        val = read_json(ws.validation, "validation file")
        ok = val["ok"]
        files, sections = val["basis"]["files"], val["basis"]["config"]
        if not (isinstance(files, dict) and isinstance(sections, dict)):
            raise TypeError("basis is not a mapping")
    except (InputError, KeyError, TypeError) as err:
        raise SafetyError(f"unreadable or incomplete validation ({err})", where, fix) from err
    if ok is not True:
        raise SafetyError(f"routes failed validation "
                          f"({violation_summary(val.get('violations') or [])})", where,
                          "fix the plan, rerun `skyplan route` and `skyplan validate`")
    now = safety_basis(ws, cfg)
    rerun = "rerun `skyplan run WS` (or the changed steps, then `skyplan validate WS`)"
    missing = [k for k in now["files"] if k not in files] + \
        [k for k in BASIS_SECTIONS if k not in sections]
    if missing:
        raise SafetyError(f"validation does not record {missing[0]}", where, rerun)
    for rel, digest in now["files"].items():
        if files[rel] != digest:
            what = "was removed" if digest is None else (
                "appeared" if files[rel] is None else "changed")
            raise SafetyError(f"validation is stale: {rel} {what} after it was validated",
                              where, rerun)
    for sec in BASIS_SECTIONS:
        diff = _first_change(sections[sec], now["config"][sec], sec)
        if diff:
            raise SafetyError(f"validation is stale: config {diff} changed after it was "
                              "validated", where, rerun)
