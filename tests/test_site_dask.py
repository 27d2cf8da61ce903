"""A tiny site through a real Dask scheduler and two workers on 127.0.0.1; the gathered site
result holds every viewpoint exactly once; a killed worker's tasks rerun to identical files."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skyplan.formats.blocks import read_blocks
from skyplan.formats.routes import read_routes
from skyplan.formats.viewpoints import read_viewpoints
from skyplan.steps import blocks as blocks_step
from skyplan.workspace import Workspace
from tests.site_fixtures import TINY_CONFIG, make_site, tiny_site_scene
from tests.util import ROOT, run_cli

pytestmark = pytest.mark.slow
DASK = Path(sys.executable).with_name("dask")
STARTUP_S = 90


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster():
    """`dask scheduler` + two `dask worker` processes on 127.0.0.1 (each its own session)."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT), DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    for _ in range(2):
        procs.append(subprocess.Popen([str(DASK), "worker", addr, "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard", "--no-nanny"],
                                      env=env, start_new_session=True, cwd=ROOT,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    from distributed import Client

    try:
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=STARTUP_S)
        yield addr, procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def _outputs(ws: Workspace) -> dict[str, bytes]:
    """Every artifact of the site and its blocks (manifests and run logs hold wall times)."""
    return {str(p.relative_to(ws.root)): p.read_bytes() for p in sorted(ws.root.rglob("*"))
            if p.is_file() and "manifests" not in p.parts and "logs" not in p.parts}


def _check_site(ws: Workspace) -> None:
    sb = read_blocks(ws.blocks_index)
    site = read_viewpoints(ws.viewpoints)
    origin = site.meta["origin"]
    assert [v.id for v in site.viewpoints] == list(range(len(site.viewpoints)))
    assert len({tuple(o) for o in origin}) == len(origin)  # no block viewpoint twice
    expected = 0
    for k, b in enumerate(sb.blocks):
        vs = read_viewpoints(ws.block(b.id).viewpoints)
        assert ws.block(b.id).load_config().viewpoints.target_bounds_xy is not None
        # the block planned its own footprint (a view-graph bridge may aim past it) ...
        t = np.array([v.target[:2] for v in vs.viewpoints])
        bridges = set(vs.meta.get("bridge_ids", []))
        assert all(m or v.id in bridges
                   for v, m in zip(vs.viewpoints, sb.owner(t) == k, strict=True))
        # ... and the site keeps every one of its viewpoints
        expected += len(vs.viewpoints)
        assert {o[1] for o in origin if o[0] == b.id} == {v.id for v in vs.viewpoints}
    assert len(site.viewpoints) == expected > 0
    # each block planned its own footprint only (viewpoints.target_bounds_xy): none dropped
    assert site.meta["planned_in_blocks"] == len(site.viewpoints)
    # the site routes photograph every site viewpoint exactly once
    routes = read_routes(ws.routes)
    shots = [w.viewpoint_id for d in routes.drones for s in d.sorties for w in s.waypoints
             if w.viewpoint_id is not None]
    assert sorted(shots) == list(range(len(site.viewpoints)))
    index = json.loads(Workspace.missions_index(ws.missions_dir).read_text())
    assert index["photos"] == len(site.viewpoints)
    for b in sb.blocks:  # every block's routes passed validate
        val = json.loads(ws.block(b.id).validation.read_text())
        assert val["ok"] is True


def test_site_on_dask_scheduler_and_two_workers(tmp_path, cluster):
    addr, procs = cluster
    ws = make_site(tmp_path / "site", tiny_site_scene(2), TINY_CONFIG)
    assert len(blocks_step.run(ws).blocks.blocks) == 2
    copy = tmp_path / "copy"
    shutil.copytree(ws.root, copy)
    r = run_cli("run", ws.root, "--blocks", "--scheduler", addr, "--to", "export-missions")
    assert r.returncode == 0, r.stderr
    assert "2 done, 0 running, 0 failed, of 2" in r.stderr  # progress lines are on stderr
    _check_site(ws)
    first = _outputs(ws)
    manifests = {p: p.read_bytes() for p in sorted(ws.blocks_dir.glob("*/manifests/*.json"))}
    # a rerun skips every fresh block (no block step runs: its manifests stay as they were)
    r = run_cli("run", ws.root, "--blocks", "--scheduler", addr, "--to", "export-missions")
    assert r.returncode == 0, r.stderr
    assert _outputs(ws) == first
    assert {p: p.read_bytes() for p in sorted(ws.blocks_dir.glob("*/manifests/*.json"))} \
        == manifests
    # the copy, with every block's routes made stale, through the cluster again; one
    # worker is killed while both are busy: its task reruns on the other worker and every
    # file comes out identical
    for man in sorted(copy.glob("blocks/*/manifests/route.json")):
        man.unlink()
    run = subprocess.Popen([sys.executable, "-m", "skyplan", "run", str(copy), "--blocks",
                            "--scheduler", addr, "--to", "export-missions"], cwd=ROOT,
                           env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    for line in run.stderr:  # progress lines are on stderr
        seen.append(line)
        if "2 running" in line:
            os.killpg(procs[1].pid, signal.SIGKILL)
            break
    _, err = run.communicate(timeout=900)
    assert run.returncode == 0, err
    assert any("2 running" in s for s in seen) and procs[1].poll() is not None
    assert "2 done, 0 running, 0 failed, of 2" in err
    again = _outputs(Workspace(copy))
    assert again.keys() == first.keys()
    assert [k for k in first if first[k] != again[k]] == []
    assert not list(copy.rglob(".*.tmp"))
    # the schedule of the site that ran takes its stage times from the blocks' own files
    from skyplan.steps import schedule as schedule_step

    schedule_step.run(ws)
    data = json.loads(ws.schedule.read_text())
    per = read_viewpoints(ws.viewpoints).meta["per_block"]
    cfg = ws.load_config()
    n = data["capture_drones"]
    for b in data["blocks"]:
        bws = ws.block(b["id"])
        assert b["source"] == {"explore": "scan", "capture": "routes",
                               "photos": "gathered viewpoints"}
        assert b["photos"] == per[b["id"]]
        length = json.loads(bws.manifest_path("scan").read_text())["path_length_m"]
        st = b["stages"]
        assert st["explore"]["duration_s"] == pytest.approx(
            length / cfg.drone.speed_mps + cfg.drone.takeoff_landing_s, abs=0.01)
        times = [d.total_time_s for d in read_routes(bws.routes).drones if d.sorties]
        assert st["capture"]["duration_s"] == pytest.approx(max(times) * len(times) / n,
                                                            abs=0.01)
        assert st["reconstruct"]["duration_s"] == pytest.approx(
            per[b["id"]] * cfg.schedule.recon_s_per_photo, abs=0.01)
