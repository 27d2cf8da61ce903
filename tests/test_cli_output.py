"""What a step command prints and keeps: the result as JSON on stdout, progress and summaries on
stderr, WS/logs/STEP.log, and command-line overrides saved for `skyplan run`."""

from __future__ import annotations

import json
import re

import numpy as np
import yaml

from skyplan.formats.viewpoints import write_viewpoints
from skyplan.workspace import Workspace
from tests.routing_scenes import config, viewpoint_set
from tests.util import run_cli

LOG_LINE = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d (INFO|WARNING|ERROR|DEBUG) +skyplan")


def _workspace(tmp_path) -> Workspace:
    ws = Workspace(tmp_path / "ws")
    run_cli("init", ws.root, check=True)
    ws.save_config(config(fleet=[{"id": "A", "airport": (-20.0, 0.0, 0.0)},
                                 {"id": "B", "airport": (20.0, 0.0, 0.0)}]))
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    pts = np.stack([15 * np.cos(a), 15 * np.sin(a), np.full_like(a, 8.0)], 1)
    write_viewpoints(ws.viewpoints, viewpoint_set(pts))
    return ws


def test_json_stdout_log_file_and_saved_override(tmp_path):
    ws = _workspace(tmp_path)
    proc = run_cli("assign", ws.root, "--drones", "3", "--json", check=True)
    res = json.loads(proc.stdout)  # stdout is the result object alone
    assert res["n_drones"] == 3 and sum(res["counts"].values()) == 40
    assert set(res["counts"]) == {"A", "B", "A-2"}
    assert "assigned 40 viewpoints to 3 drones" in proc.stderr

    log = ws.log_path("assign").read_text().splitlines()
    assert log and all(LOG_LINE.match(line) for line in log), log
    assert "start assign" in log[0] and any("done in" in line for line in log)
    assert "assigned 40 viewpoints" in log[-1]  # the command's summary too

    # the override is in WS/skyplan.yaml: `run` keeps three drones instead of undoing it
    assert yaml.safe_load(ws.config_path.read_text())["routing"]["drones"] == 3
    rep = json.loads(run_cli("run", ws.root, "--from", "assign", "--to", "assign", "--json",
                             check=True).stdout)
    assert rep["skipped"] == ["assign"] and rep["ran"] == []
    run_cli("run", ws.root, "--from", "assign", "--to", "assign", "--force", check=True)
    assert len(json.loads(ws.assignment.read_text())["drones"]) == 3


def test_a_failing_step_logs_its_error_and_prints_one_line(tmp_path):
    ws = _workspace(tmp_path)
    proc = run_cli("route", ws.root, "--json")  # no assignment yet
    assert proc.returncode != 0 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1
    log = ws.log_path("route").read_text()
    assert "ERROR" in log and "failed after" in log


def test_help_alias_and_bad_override(tmp_path):
    assert "Usage" in run_cli("-h", check=True).stdout
    assert "--json" in run_cli("fuse", "-h", check=True).stdout
    ws = _workspace(tmp_path)
    before = ws.config_path.read_bytes()
    proc = run_cli("viewpoints", ws.root, "--method", "sideways")
    assert proc.returncode != 0 and "--method sideways" in proc.stderr
    assert ws.config_path.read_bytes() == before  # a refused override is not saved


def test_a_failed_step_detaches_its_log(tmp_path):
    """A Dask worker runs many blocks: a failed step's log file must not catch the next
    step's lines (district b07's route.log once held b14's fuse)."""
    from skyplan.logs import LOGGER, step_log

    a, b = Workspace(tmp_path / "a"), Workspace(tmp_path / "b")
    a.root.mkdir()
    b.root.mkdir()
    before = list(LOGGER.handlers)
    try:
        with step_log(a, "route"):
            raise ValueError("boom")
    except ValueError:
        pass
    assert LOGGER.handlers == before
    with step_log(b, "fuse") as log:
        log.info("only in b")
    text = (a.root / "logs" / "route.log").read_text()
    assert "boom" in text and "only in b" not in text
    assert "only in b" in (b.root / "logs" / "fuse.log").read_text()
