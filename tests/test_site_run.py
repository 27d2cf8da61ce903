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
