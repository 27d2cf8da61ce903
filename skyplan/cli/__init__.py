"""Command-line interface: thin typer adapters that parse options and call a step.

Each ``skyplan/cli/<group>.py`` module defines ``register(app)`` (found automatically);
:func:`main` is the one error boundary: errors of the :class:`~skyplan.errors.SkyplanError`
family, OS errors (disk full, read-only, permission), SIGINT/SIGTERM and, as a last resort,
any other exception become one line on stderr and the documented exit code (see
:mod:`skyplan.errors`); a traceback and the libraries' warnings only with ``--debug``.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import signal
import sys
import warnings

import typer

from skyplan import __version__
from skyplan.errors import Interrupted, SkyplanError, from_os_error
from skyplan.ui import err_console, is_debug, set_debug, set_quiet

# Every module in this package that defines ``register(app)`` adds its commands; their
# ``ORDER`` (default 100) sets where they appear in ``--help``.

def _command_modules() -> list:
    mods = []
    for info in pkgutil.iter_modules(__path__):
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "register"):
            mods.append(mod)
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.__name__))


app = typer.Typer(no_args_is_help=True, pretty_exceptions_enable=False,
                  context_settings={"help_option_names": ["-h", "--help"]},
                  help="Plan multi-drone 3D-scanning flights and measure the reconstructed model. "
                  "Progress and summaries go to stderr (and WS/logs/STEP.log); with --json a "
                  "step prints its result object on stdout.")

def _version(value: bool) -> None:
    if value:
        typer.echo(f"skyplan {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bars or summaries"),
    debug: bool = typer.Option(False, "--debug", help="show tracebacks on errors"),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="print the version and exit"),
) -> None:
    set_quiet(quiet)
    set_debug(debug)
    if debug:
        warnings.resetwarnings()


for _mod in _command_modules():
    _mod.register(app)


_signalled: list[int] = []


def _on_signal(signum, frame) -> None:
    _signalled.append(signum)
    raise Interrupted(signum)


def _interrupted(signum: int) -> None:
    """The interrupted line and exit 128 + signal. The writers' cleanup already ran while the
    exception unwound to here; exiting at once keeps a late signal from changing the code."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)  # a second Ctrl-C must not leave a mess
    name = signal.Signals(signum).name
    err_console.print(f"interrupted ({name}): the running step stopped and removed its "
                      "temporary files; earlier outputs are unchanged", markup=False,
                      soft_wrap=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(128 + signum)


def _fail(line: str, code: int) -> None:
    err_console.print(f"error: {line}", markup=False, soft_wrap=True)
    sys.exit(code)


def main() -> None:
    """Console-script entry point and the one error boundary (usage errors are click's)."""
    _signalled.clear()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    warnings.simplefilter("ignore")  # library warnings are noise beside our one line
    try:
        import numpy as np

        np.seterr(all="ignore")
        app()
    except SkyplanError as err:
        if _signalled:
            _interrupted(_signalled[0])
        if is_debug():
            raise
        _fail(err.line(), err.exit_code)
    except Interrupted as sig:
        _interrupted(sig.signum)
    except OSError as err:
        if _signalled:  # the signal surfaced as another error (e.g. inside an import)
            _interrupted(_signalled[0])
        if is_debug():
            raise
        fault = from_os_error(err)
        _fail(fault.line(), fault.exit_code)
    except MemoryError:
        if _signalled:
            _interrupted(_signalled[0])
        if is_debug():
            raise
        _fail("out of memory — use coarser settings (planning.voxel_size_m, "
              "planning.occupancy_voxel_m) or split the site with `skyplan blocks`", 5)
    except Exception as err:  # noqa: BLE001 - the last resort of the boundary
        if _signalled:  # the signal surfaced as another error (e.g. inside an import)
            _interrupted(_signalled[0])
        if is_debug():
            raise
        _fail(f"internal error ({type(err).__name__}: {err}) — this is a bug; rerun with "
              "--debug for the traceback and report it", 1)
