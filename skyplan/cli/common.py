"""What every step command shares: the ``--json`` option and running a step through the table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from skyplan.ui import emit


def json_option() -> Any:
    return typer.Option(False, "--json", help="print the result object as JSON on stdout")


def run_step(step: str, workspace: Path, as_json: bool, overrides: dict[str, Any] | None = None,
             source: str = "", **kwargs: Any) -> tuple[Any, Any]:
    """Load ``WS``'s config (applying and saving command-line ``overrides``), run ``step``
    through :func:`skyplan.pipeline.execute`, print ``--json``; returns (result, workspace)."""
    from skyplan.pipeline import execute
    from skyplan.workspace import Workspace

    ws = Workspace(workspace)
    cfg = ws.override_config(overrides or {}, source)
    res = execute(step, ws, cfg, keep_log=True, **kwargs)
    emit(res, as_json)
    return res, ws
