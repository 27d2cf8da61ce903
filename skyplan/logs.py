"""Logging: stdlib ``logging`` under the ``skyplan`` logger, one log file per step.

While a step runs (:func:`step_log`, entered by :func:`skyplan.pipeline.execute`) every record
of the ``skyplan`` logger — the step's :func:`skyplan.ui.info` lines included — goes to
``WS/logs/STEP.log`` with its time and level; the terminal shows the same lines on stderr.
Logs are not artifacts: they carry wall-clock times and are not digested by manifests.

Modules log with ``logging.getLogger(__name__)`` (names under ``skyplan.``). Third-party tools
that write their own log get a file beside the step's: :func:`tool_log_path` (COLMAP's is
``WS/logs/colmap.log``, see :func:`colmap_logging`).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path

from skyplan.workspace import Workspace

LOGGER = logging.getLogger("skyplan")
FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"
DATEFMT = "%Y-%m-%dT%H:%M:%S"


def step_log_dir(ws: Workspace) -> Path:
    """``WS/logs/`` (created)."""
    ws.logs_dir.mkdir(parents=True, exist_ok=True)
    return ws.logs_dir


def tool_log_path(ws: Workspace, tool: str) -> Path:
    """Where an external tool's own log goes: ``WS/logs/TOOL.log`` (its folder created)."""
    step_log_dir(ws)
    return ws.log_path(tool)


@contextlib.contextmanager
def step_log(ws: Workspace, step: str, keep: bool = False) -> Iterator[logging.Logger]:
    """Send the ``skyplan`` logger to ``WS/logs/STEP.log`` (replaced) while the step runs.

    The file records the start, the end with the wall time, or the error that stopped it. A
    step that creates its workspace (``init``) has its lines kept until the folder exists.
    ``keep``: the file stays attached after a successful step (a command's summary lines go
    there too) until the next step's log or :func:`detach`.
    """
    detach()
    formatter = logging.Formatter(FORMAT, DATEFMT)
    if ws.root.is_dir():
        handler: logging.Handler = logging.FileHandler(tool_log_path(ws, step), mode="w",
                                                       encoding="utf-8")
    else:
        handler = _Buffer()
    handler.setFormatter(formatter)
    handler.setLevel(logging.DEBUG)
    old_level = LOGGER.level
    LOGGER.addHandler(handler)
    LOGGER.setLevel(logging.DEBUG)
    log = logging.getLogger(f"skyplan.steps.{step}")
    t0 = time.perf_counter()
    log.info("start %s in %s", step, ws.root)
    try:
        yield log
    except BaseException as err:
        log.error("failed after %.1f s: %s", time.perf_counter() - t0,
                  err.line() if hasattr(err, "line") else repr(err))
        LOGGER.removeHandler(handler)    # a Dask worker runs the next block's steps
        LOGGER.setLevel(old_level)
        handler.close()
        raise
    else:
        log.info("done in %.1f s", time.perf_counter() - t0)
        if isinstance(handler, _Buffer) and ws.root.is_dir():  # the workspace exists now
            LOGGER.removeHandler(handler)
            file = logging.FileHandler(tool_log_path(ws, step), mode="w", encoding="utf-8")
            file.setFormatter(formatter)
            for record in handler.records:
                file.emit(record)
            handler = file
            LOGGER.addHandler(handler)
        if keep:
            _kept.append((handler, old_level))
            return
    LOGGER.removeHandler(handler)
    LOGGER.setLevel(old_level)
    handler.close()


_kept: list[tuple[logging.Handler, int]] = []


def detach() -> None:
    """Close the log file a finished step left attached (see :func:`step_log`'s ``keep``)."""
    while _kept:
        handler, level = _kept.pop()
        LOGGER.removeHandler(handler)
        LOGGER.setLevel(level)
        handler.close()


class _Buffer(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@contextlib.contextmanager
def colmap_logging(ws: Workspace, level: int = 0) -> Iterator[Path]:
    """Keep COLMAP's own log (glog, from ``level``: 0 info, 1 warning, 2 error) in
    ``WS/logs/colmap.log`` instead of discarding it, and nothing of it on the terminal;
    yields that path. glog names its file PREFIX.DATE-TIME.PID; it is renamed at the end."""
    import pycolmap

    path = tool_log_path(ws, "colmap")
    prefix = path.with_name(".colmap.glog.")
    lg = pycolmap.logging
    saved = (lg.minloglevel, lg.logtostderr, lg.alsologtostderr, lg.stderrthreshold)
    lg.logtostderr, lg.alsologtostderr, lg.stderrthreshold, lg.minloglevel = False, False, 3, level
    lg.set_log_destination(lg.INFO, str(prefix))  # the INFO file holds every severity
    lg.set_log_destination(lg.WARNING, "")
    lg.set_log_destination(lg.ERROR, "")
    try:
        yield path
    finally:
        lg.set_log_destination(lg.INFO, "")  # closes (and flushes) the file
        lg.minloglevel, lg.logtostderr, lg.alsologtostderr, lg.stderrthreshold = saved
        made = sorted(prefix.parent.glob(prefix.name + "*"), key=lambda p: p.stat().st_mtime)
        if made:
            made[-1].replace(path)
        for extra in made[:-1]:
            extra.unlink(missing_ok=True)
