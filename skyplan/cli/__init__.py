"""Command-line interface: thin typer adapters that parse options and call a step.

Each ``skyplan/cli/<group>.py`` module defines ``register(app)`` (found automatically);
errors of the :class:`~skyplan.errors.SkyplanError` family become one line on stderr
and a non-zero exit
(a traceback only with ``--debug``).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import typer

from skyplan import __version__
from skyplan.errors import SkyplanError
from skyplan.ui import err_console, set_quiet

# Every module in this package that defines ``register(app)`` adds its commands; their
# ``ORDER`` (default 100) sets where they appear in ``--help``.

def _command_modules() -> list:
    mods = []
    for info in pkgutil.iter_modules(__path__):
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "register"):
            mods.append(mod)
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.__name__))


app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Plan multi-drone 3D-scanning flights and measure the reconstructed model.")
_debug = {"on": False}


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
    _debug["on"] = debug


for _mod in _command_modules():
    _mod.register(app)


def main() -> None:
    """Console-script entry point (usage errors are click's; our errors are one line)."""
    try:
        app()
    except SkyplanError as err:
        if _debug["on"]:
            raise
        err_console.print(f"error: {err.line()}", markup=False, soft_wrap=True)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        err_console.print("interrupted: outputs of the running step were left as they were")
        sys.exit(130)
