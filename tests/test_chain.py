"""The chain as `skyplan run` drives it: order, freshness, and reruns after a config edit."""

from __future__ import annotations

import json

import pytest
import yaml

from skyplan.pipeline import step_names
from tests.util import run_cli

# coarse settings: the sculpture scene, small depth faces, big voxels, a coarse GSD
FAST = {
    "planning": {"gsd_m": 0.002, "voxel_size_m": 0.25, "occupancy_voxel_m": 0.3,
                 "overlap_front": 0.6, "overlap_side": 0.5},
    "scanner": {"face_resolution_px": 64},
    "scan": {"spacing_m": 5.0, "ring_step_m": 4.0, "outer_rings": 2},
}


def _manifests(ws):
    return {p.stem: json.loads(p.read_text()) for p in (ws / "manifests").glob("*.json")}


@pytest.mark.slow
def test_run_skips_fresh_and_reruns_what_a_setting_affects(tmp_path):
    cfg = tmp_path / "fast.yaml"
    cfg.write_text(yaml.safe_dump({"preset": "default", **FAST}))
    ws = tmp_path / "ws"
    run_cli("init", ws, "--scene", "sculpture", "--config", cfg, check=True)
    first = run_cli("run", ws, "--to", "export-missions", check=True)
    upto = step_names()[: step_names().index("export-missions") + 1]
    for name in upto:
        assert f"▶ {name}" in first.stderr, name
    done = _manifests(ws)
    assert set(upto) <= set(done)
    assert (ws / "missions").is_dir() and json.loads((ws / "validation.json").read_text())["ok"]

    again = run_cli("run", ws, "--to", "export-missions", check=True)
    assert "▶" not in again.stderr  # everything fresh

    # a routing-only setting: the exploration and the viewpoints stay, allocation reruns
    data = yaml.safe_load((ws / "skyplan.yaml").read_text())
    data["routing"]["endurance_scale"] = 3.0
    (ws / "skyplan.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    third = run_cli("run", ws, "--to", "export-missions", check=True)
    for name in ("scan", "fuse", "viewpoints", "coverage"):
        assert f"▶ {name}" not in third.stderr, name
    assert "▶ assign" in third.stderr
    assert _manifests(ws)["fuse"] == done["fuse"]

    bad = run_cli("run", ws, "--from", "nosuchstep")
    assert bad.returncode != 0 and "unknown step 'nosuchstep'" in bad.stderr
