"""Terminal output: a shared rich console, progress bars that stay quiet in pipelines."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

T = TypeVar("T")

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)
_state = {"quiet": False, "debug": False}


def set_quiet(quiet: bool) -> None:
    _state["quiet"] = quiet


def is_quiet() -> bool:
    return _state["quiet"]


def set_debug(debug: bool) -> None:
    """--debug: tracebacks and library diagnostics are shown instead of routed away."""
    _state["debug"] = debug


def is_debug() -> bool:
    return _state["debug"]


def info(msg: str) -> None:
    """A line of normal output (suppressed by --quiet)."""
    if not _state["quiet"]:
        console.print(msg, soft_wrap=True)


def track(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a progress bar on a terminal; plain iteration when quiet or piped."""
    if _state["quiet"] or not sys.stdout.isatty():
        yield from items
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeRemainingColumn())
    with Progress(*columns, console=console, transient=True) as prog:
        task = prog.add_task(description, total=total if total is not None else
                             (len(items) if hasattr(items, "__len__") else None))
        for item in items:
            yield item
            prog.advance(task)
