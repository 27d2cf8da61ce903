"""`skyplan run --blocks` on a local Dask cluster: a failing block fails alone, in one line."""

from __future__ import annotations

import pytest

from skyplan.site_run import stages
from skyplan.steps import blocks as blocks_step
from tests.site_fixtures import TINY_CONFIG, make_site, tiny_site_scene
from tests.util import run_cli


def test_stages_follow_the_pipeline():
    assert stages(None, None) == [("explore", "scan", "export-missions"),
                                  ("capture", "capture", "capture"),
                                  ("reconstruct", "reconstruct", "evaluate")]
    assert stages("fuse", "route") == [("explore", "fuse", "route")]
    assert stages("validate", "reconstruct") == [("explore", "validate", "export-missions"),
                                                 ("capture", "capture", "capture"),
                                                 ("reconstruct", "reconstruct", "reconstruct")]


@pytest.mark.slow
def test_failed_block_reported_others_finish(tmp_path):
    ws = make_site(tmp_path / "site", tiny_site_scene(2), TINY_CONFIG)
    assert [b.id for b in blocks_step.run(ws).blocks.blocks] == ["b00", "b01"]
    ws.block("b01").gt_labels.unlink()  # b01's scene is now unreadable
    r = run_cli("run", ws.root, "--blocks", "--workers", "1", "--to", "scan")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "1 of 2 blocks failed (first: b01: explore:" in r.stderr
    assert "gt_labels.npy" in r.stderr
    assert ws.block("b00").scan_frames.exists() and not ws.block("b01").scan_dir.exists()
    assert "1 done, 0 running, 1 failed, of 2" in r.stderr  # progress lines are on stderr
    assert not ws.viewpoints.exists()  # nothing gathered from a partial site
    r = run_cli("run", ws.root, "--workers", "2")
    assert r.returncode != 0 and "need --blocks" in r.stderr


def test_worker_threads_share_the_cores(monkeypatch):
    """Each local worker gets cores // workers threads (at least 1) for its compiled kernels;
    a thread count set in the environment is passed on."""
    from skyplan.site_run import THREAD_VARS, worker_env

    for k in THREAD_VARS:
        monkeypatch.delenv(k, raising=False)
    assert worker_env(2, cores=2) == {k: "1" for k in THREAD_VARS}
    assert worker_env(1, cores=2) == {k: "2" for k in THREAD_VARS}
    assert worker_env(3, cores=8)["NUMBA_NUM_THREADS"] == "2"
    assert worker_env(4, cores=2)["OMP_NUM_THREADS"] == "1"
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    env = worker_env(2, cores=2)
    assert env["OMP_NUM_THREADS"] == "3" and env["NUMBA_NUM_THREADS"] == "1"
