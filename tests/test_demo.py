"""`skyplan demo`: a failing plan does not stop the others; the table says where it failed."""

from __future__ import annotations

import yaml

from tests.util import run_cli


def test_demo_reports_every_failed_plan_and_exits_nonzero(tmp_path):
    cfg = tmp_path / "bad.yaml"
    # a voxel budget no exploration fits: skyplan's chain stops at scan or fuse
    cfg.write_text(yaml.safe_dump({"preset": "default", "fuse": {"max_grid_voxels": 1000}}))
    out = tmp_path / "demo"
    p = run_cli("demo", out, "--scene", "sculpture", "--config", cfg)
    assert p.returncode != 0
    line = p.stderr.strip()
    assert line.startswith("error:") and "\n" not in line, p.stderr
    assert "3 of 3 plans failed" in line and "lawnmower" in line and "oblique" in line
    table = (out / "comparison.md").read_text()
    status = next(r for r in table.splitlines() if r.startswith("| status"))
    cells = [c.strip() for c in status.strip("|").split("|")][1:]
    assert len(cells) == 3 and not any(c == "ok" for c in cells)
    assert "max_grid_voxels" in cells[0]                       # skyplan: the real cause
    assert all("no exploration to share" in c for c in cells[1:])  # baselines: why they stop
