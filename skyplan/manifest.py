"""Step manifests: what a step consumed and produced, so `skyplan run` can tell stale from fresh.

``WS/manifests/STEP.json`` records the skyplan version, the digest of the config sections the
step reads, and the content digests of its input and output files. A step is fresh when all of
them are unchanged. Which sections, inputs and outputs a step has is declared once, in the step
table (:data:`skyplan.pipeline.TABLE`); this module only writes and checks the records.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from skyplan import __version__
from skyplan.config import SkyplanConfig
from skyplan.fileio import file_digest, write_json
from skyplan.workspace import Workspace


def write_manifest(ws: Workspace, step: str, cfg: SkyplanConfig, sections: Iterable[str],
                   inputs: Iterable[Path], outputs: Iterable[Path], started: float,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Record a finished step (files that do not exist are left out of the record)."""
    sections = sorted(sections)
    manifest = {
        "step": step,
        "version": __version__,
        "config_digest": cfg.digest(*sections),
        "config_sections": sections,
        "inputs": {ws.rel(p): file_digest(p) for p in inputs if Path(p).exists()},
        "outputs": {ws.rel(p): file_digest(p) for p in outputs if Path(p).exists()},
        "wall_s": round(time.time() - started, 3),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if extra:
        manifest.update(extra)
    write_json(ws.manifest_path(step), manifest)
    return manifest


def read_manifest(ws: Workspace, step: str) -> dict[str, Any] | None:
    """The step's manifest, or None when it never ran (or its record is unreadable)."""
    path = ws.manifest_path(step)
    if not path.exists():
        return None
    try:
        man = json.loads(path.read_bytes())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None  # a damaged manifest makes its step stale (it reruns)
    return man if isinstance(man, dict) else None


def settings_match(man: dict[str, Any] | None, cfg: SkyplanConfig,
                   sections: Iterable[str] | None = None) -> bool:
    """True when a manifest was written by this skyplan version, for the config sections
    ``sections`` (from the step table) and with the settings ``cfg`` has in them now."""
    if man is None or man.get("version") != __version__:
        return False
    recorded = man.get("config_sections", [])
    if not isinstance(recorded, list) or not {str(k).split(".")[0] for k in recorded} <= set(
            type(cfg).model_fields):  # a dotted name is one setting of a section
        return False
    if sections is not None and sorted(sections) != sorted(recorded):
        return False
    return man.get("config_digest") == cfg.digest(*recorded)


def files_match(ws: Workspace, man: dict[str, Any], group: str) -> bool:
    """True when every file the manifest records in ``group`` (inputs, outputs) is unchanged."""
    files = man.get(group, {})
    if not isinstance(files, dict):
        return False
    for rel, digest in files.items():
        p = ws.root / rel
        if not p.exists() or file_digest(p) != digest:
            return False
    return True


def is_fresh(ws: Workspace, step: str, cfg: SkyplanConfig,
             sections: Iterable[str] | None = None) -> bool:
    """True when the step's outputs exist and its inputs and config are unchanged.

    ``sections`` are the ones the step reads now (from the step table); a manifest written
    when the step read other sections is stale.
    """
    man = read_manifest(ws, step)
    return (settings_match(man, cfg, sections) and files_match(ws, man, "inputs")
            and files_match(ws, man, "outputs"))
