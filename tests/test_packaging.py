"""A wheel built from the repository carries its presets: `init` works from an installed copy."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile

import pytest
import yaml

from tests.util import ROOT


@pytest.mark.slow
def test_wheel_has_presets_and_init_runs_from_it(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "skyplan", src / "skyplan",
                    ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", str(src), "-w", str(tmp_path / "dist")], check=True,
                   capture_output=True)
    (wheel,) = (tmp_path / "dist").glob("skyplan-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"skyplan/presets/default.yaml", "skyplan/presets/demo.yaml",
            "skyplan/presets/rigs/m350-p1-35mm.yaml"} <= names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)  # what pip install puts in site-packages
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()
    env = dict(os.environ, PYTHONPATH=str(site))

    def skyplan(*args):
        return subprocess.run([sys.executable, "-m", "skyplan", *map(str, args)], cwd=run_dir,
                              env=env, capture_output=True, text=True)

    where = subprocess.run([sys.executable, "-c", "import skyplan; print(skyplan.__file__)"],
                           cwd=run_dir, env=env, capture_output=True, text=True, check=True)
    assert where.stdout.strip().startswith(str(site))  # the wheel's copy, not the checkout
    (run_dir / "c.yaml").write_text("preset: default\nrig: m350-p1-35mm\nseed: 3\n")
    proc = skyplan("init", run_dir / "ws", "--config", run_dir / "c.yaml")
    assert proc.returncode == 0, proc.stderr
    cfg = yaml.safe_load((run_dir / "ws" / "skyplan.yaml").read_text())
    assert cfg["seed"] == 3 and cfg["camera"]["width_px"] == 8192
    assert cfg["export"]["dji_payload_enum"] == 50
    (run_dir / "d.yaml").write_text("preset: demo\n")
    proc = skyplan("init", run_dir / "ws2", "--config", run_dir / "d.yaml")
    assert proc.returncode == 0, proc.stderr
