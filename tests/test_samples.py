"""The sample data in data/samples/ works with init --scene and import-depth."""

from __future__ import annotations

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.formats.scan import read_scan
from skyplan.scenes import import_mesh
from skyplan.steps import import_depth
from skyplan.workspace import Workspace
from tests.util import ROOT

SAMPLES = ROOT / "data" / "samples"


def test_sample_mesh_imports_recentred():
    s = import_mesh(SAMPLES / "gabled_house.obj")
    lo, hi = s.bounds
    assert np.isclose(lo[2], 0.0) and np.allclose((lo + hi)[:2], 0.0, atol=1e-4)
    assert np.allclose(hi - lo, [19.1, 10.6, 17.5], atol=1e-3)


def test_sample_tum_sequence_imports(tmp_path):
    ws = Workspace(tmp_path / "ws")
    ws.root.mkdir()
    ws.save_config(SkyplanConfig())
    res = import_depth.run(ws, SAMPLES / "tum_pavilion")
    assert res.layout == "tum" and res.frames == 12 and res.skipped == 0
    assert res.valid_fraction > 0.3
    sc = read_scan(ws.scan_dir)
    assert sc.frames[0].width == 80 and np.isclose(sc.frames[0].K[0, 0], 62.0)
    # the exact poses (not the +-10 ms neighbours) were associated: 9 m from the centre
    r = np.linalg.norm(sc.rig_poses[:, :2], axis=1)
    assert np.allclose(r, 9.0, atol=1e-5)
