import pytest

from skyplan.config import SkyplanConfig
from skyplan.manifest import is_fresh, write_manifest
from skyplan.workspace import Workspace, atomic_dir, atomic_path, write_json


def test_atomic_path_keeps_old_on_failure(tmp_path):
    p = tmp_path / "a.json"
    write_json(p, {"v": 1})
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("boom")
    assert p.read_text().strip().startswith("{") and '"v": 1' in p.read_text()
    assert [x.name for x in tmp_path.iterdir()] == ["a.json"]


def test_atomic_dir_swaps(tmp_path):
    d = tmp_path / "out"
    with atomic_dir(d) as tmp:
        (tmp / "x").write_text("1")
    with pytest.raises(ValueError), atomic_dir(d) as tmp:
        (tmp / "y").write_text("2")
        raise ValueError
    assert sorted(p.name for p in d.iterdir()) == ["x"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_manifest_freshness(tmp_path):
    ws = Workspace(tmp_path)
    cfg = SkyplanConfig()
    ws.save_config(cfg)
    src = tmp_path / "in.txt"
    src.write_text("a")
    out = tmp_path / "out.txt"
    out.write_text("b")
    write_manifest(ws, "s", cfg, ("planning",), [src], [out], started=0.0)
    assert is_fresh(ws, "s", cfg)
    cfg2 = SkyplanConfig()
    cfg2.camera.focal_mm = 24
    assert is_fresh(ws, "s", cfg2)  # camera is not one of its sections
    cfg2.planning.gsd_m = 0.01
    assert not is_fresh(ws, "s", cfg2)
    src.write_text("changed")
    assert not is_fresh(ws, "s", cfg)


def test_atomic_outputs_are_readable(tmp_path):
    p = tmp_path / "f.txt"
    with atomic_path(p) as tmp:
        tmp.write_text("x")
    with atomic_dir(tmp_path / "d") as tmp:
        (tmp / "y").write_text("y")
    assert p.stat().st_mode & 0o044 and (tmp_path / "d").stat().st_mode & 0o055
