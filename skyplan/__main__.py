"""``python -m skyplan``: a signal during start-up exits quietly; then the CLI takes over."""

import os
import signal
import sys


def _early(signum, frame) -> None:
    sys.stderr.write(f"interrupted ({signal.Signals(signum).name}) while starting: nothing was "
                     "written\n")
    os._exit(128 + signum)


for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, _early)

from skyplan.cli import main  # noqa: E402

main()
