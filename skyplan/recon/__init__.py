"""Reconstruction algorithms behind `skyplan reconstruct`: image pairing from the plan,
COLMAP sparse stage (pose priors, sub-model merging, the prior check of misplaced photos),
CPU dense stereo and meshing."""

import signal
import threading
from types import ModuleType


def load_pycolmap() -> ModuleType:
    """pycolmap, with skyplan's SIGINT/SIGTERM handlers kept: importing it installs glog's
    failure-signal handler, which would answer a SIGTERM with a stack trace and an abort (no
    cleanup, temporary folders left behind)."""
    if threading.current_thread() is not threading.main_thread():
        import pycolmap

        return pycolmap
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    import pycolmap

    for s, handler in saved.items():
        if handler is not None:
            signal.signal(s, handler)
    return pycolmap
