"""Terminal output. stdout carries only results (``--json`` objects, tables asked for); every
progress bar, status line and summary goes to stderr, and to the running step's log file
through the ``skyplan`` logger (:mod:`skyplan.logs`).

:func:`activity` shows one live line per step on a terminal (spinner, phase, elapsed time);
:func:`track` adds a bar to it; :func:`phase` says what the step is doing now.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

T = TypeVar("T")

console = Console(highlight=False)  # stdout: results only
err_console = Console(stderr=True, highlight=False)
log = logging.getLogger("skyplan")
_state: dict[str, Any] = {"quiet": False, "debug": False, "progress": None, "task": None}


def set_quiet(quiet: bool) -> None:
    _state["quiet"] = quiet


def is_quiet() -> bool:
    return _state["quiet"]


def set_debug(debug: bool) -> None:
    """--debug: tracebacks and library diagnostics are shown instead of routed away."""
    _state["debug"] = debug


def is_debug() -> bool:
    return _state["debug"]


def _live() -> bool:
    return not _state["quiet"] and err_console.is_terminal


def _plain(msg: str) -> str:
    try:
        return Text.from_markup(msg).plain
    except Exception:  # noqa: BLE001 - text that only looks like markup
        return msg


def info(msg: str) -> None:
    """A line of normal output on stderr (suppressed by --quiet) and in the step's log."""
    log.info(_plain(msg))
    if not _state["quiet"]:
        err_console.print(msg, soft_wrap=True)


def warn(msg: str) -> None:
    """A warning on stderr (shown even with --quiet) and in the step's log."""
    log.warning(_plain(msg))
    err_console.print(f"[yellow]warning:[/yellow] {msg}", soft_wrap=True)


def phase(text: str) -> None:
    """What the running step does now: logged, and shown on its live line."""
    log.info(text)
    prog, task = _state["progress"], _state["task"]
    if prog is not None and task is not None:
        prog.update(task, description=f"{_state['step']}: {text}")


@contextlib.contextmanager
def activity(step: str) -> Iterator[None]:
    """One live status line for ``step`` on a terminal's stderr (nothing when piped/quiet)."""
    if not _live() or _state["progress"] is not None:
        yield
        return
    columns = (SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, console=err_console, transient=True) as prog:
        _state.update(progress=prog, step=step, task=prog.add_task(step, total=None))
        try:
            yield
        finally:
            _state.update(progress=None, task=None)


def track(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a progress bar on stderr (in the step's live display when there is one);
    plain iteration when quiet or piped. Start and end are logged."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)
    log.info("%s: %s items", description, total if total is not None else "?")
    if not _live():
        yield from items
        return
    own = _state["progress"] is None
    ctx = activity(description) if own else contextlib.nullcontext()
    with ctx:
        prog = _state["progress"]
        task = prog.add_task(description, total=total)
        try:
            for item in items:
                yield item
                prog.advance(task)
        finally:
            prog.remove_task(task)


def jsonable(obj: Any) -> Any:
    """A step's result as plain JSON data (dataclasses, pydantic models, numpy, paths)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if hasattr(obj, "model_dump"):
        return jsonable(obj.model_dump(mode="json"))
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit(result: Any, as_json: bool) -> None:
    """``--json``: the result object on stdout (``skyplan STEP --json WS | jq`` works)."""
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result), indent=1, sort_keys=True) + "\n")
        sys.stdout.flush()
