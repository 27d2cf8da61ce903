"""Test helpers: run the CLI in a subprocess against this checkout."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str | os.PathLike, check: bool = False) -> subprocess.CompletedProcess:
    """Run ``python -m skyplan ARGS`` from this checkout; returns the completed process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "skyplan", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"skyplan {' '.join(map(str, args))} failed:\n{proc.stderr}")
    return proc
