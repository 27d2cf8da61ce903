"""The README's quick tour runs verbatim (with the small settings the README names: C)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from tests.util import ROOT


def tour_commands() -> str:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Quick tour"):]
    return re.search(r"```sh\n(.*?)```", section, re.S).group(1)


def test_tour_lists_only_real_commands():
    from skyplan.cli import app  # every `$S <command>` of the tour exists

    names = {c.name or c.callback.__name__ for c in app.registered_commands}
    used = re.findall(r"^\$S (\S+)", tour_commands(), re.M)
    assert used and set(used) <= names, set(used) - names


@pytest.mark.slow
@pytest.mark.timeout(2400)  # two full chains with photos and reconstruction
def test_quick_tour_runs_verbatim(tmp_path):
    venv = tmp_path / ".venv" / "bin"
    venv.mkdir(parents=True)
    exe = venv / "skyplan"  # the tour's `.venv/bin/skyplan`, here this checkout's CLI
    exe.write_text(f'#!/bin/sh\nPYTHONPATH="{ROOT}" exec "{sys.executable}" -m skyplan "$@"\n')
    exe.chmod(0o755)
    script = tmp_path / "tour.sh"
    script.write_text("set -e\n" + tour_commands())
    env = dict(os.environ, C=str(ROOT / "tests" / "tour.yaml"))
    proc = subprocess.run(["bash", str(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    ws = tmp_path / "work" / "ws"
    assert (ws / "missions" / "flight-card.html").exists()
    assert (ws / "eval" / "report.json").exists()
    assert (tmp_path / "work" / "ws2" / "eval" / "report.json").exists()
    assert "ws2" in proc.stdout and "A_sortie01of" in proc.stdout
