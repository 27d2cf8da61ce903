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

# `python -m` puts the current folder first on the import path: inside a workspace its
# `coverage/` folder would shadow the `coverage` package. Keep it only where skyplan lives.
if sys.path and os.path.abspath(sys.path[0] or os.curdir) != os.path.dirname(
        os.path.dirname(os.path.abspath(__file__))):
    sys.path.pop(0)

from skyplan.cli import main  # noqa: E402

main()
