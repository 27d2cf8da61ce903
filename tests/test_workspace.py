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


def test_typed_artifacts_round_trip(tmp_path):
    """save_X then load_X gives X back, at the path the layout names; routes come with the
    exact bytes they were parsed from (what a verdict's digest is taken of)."""

    from skyplan.errors import InputError
    from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint
    from skyplan.formats.viewpoints import Viewpoint, ViewpointSet

    ws = Workspace(tmp_path / "ws")
    ws.root.mkdir()
    with pytest.raises(InputError, match="missing routes file") as err:
        ws.load_routes()
    assert "skyplan route" in err.value.line()
    wps = [Waypoint((0.0, 0.0, 0.0), None, 90.0, 0.0), Waypoint((3.0, 4.0, 5.0), 7, 180.0, -30.0),
           Waypoint((0.0, 0.0, 0.0), None, 180.0, -30.0)]
    routes = Routes(drones=[DroneRoute("A", (0.0, 0.0, 0.0),
                                       [Sortie(wps, length_m=14.14, duration_s=60.0)])])
    ws.save_routes(routes)
    back, raw = ws.load_routes_bytes()
    assert back == routes
    assert raw == ws.routes.read_bytes()
    vs = ViewpointSet(camera=SkyplanConfig().camera, viewpoints=[
        Viewpoint(7, (3.0, 4.0, 5.0), 180.0, -30.0, (3.0, 6.0, 5.0), 2.0, 0.001, (0.0, -1.0, 0.0))])
    ws.save_viewpoints(vs)
    assert ws.viewpoints.exists() and ws.viewpoints_csv.exists()
    got = ws.load_viewpoints()
    assert got.viewpoints == vs.viewpoints and got.ids == [7]


def _sha(*parts: bytes) -> str:
    import hashlib

    h = hashlib.sha256()
    for p in parts:
        h.update(p)
    return h.hexdigest()


def test_file_digest_reuse_never_hides_a_change(tmp_path):
    """A reused digest equals a fresh one; an in-place change of the same size (even with
    the old mtime put back) and a replaced file are seen; a just-written file is not kept."""
    import os

    from skyplan import fileio
    from skyplan.workspace import file_digest

    d = tmp_path / "scan"
    (d / "depth").mkdir(parents=True)
    (d / "depth" / "a.png").write_bytes(b"aaaa")
    (d / "frames.json").write_bytes(b"{}")
    old = 1_000_000_000
    for p in (d / "depth" / "a.png", d / "frames.json"):
        os.utime(p, ns=(old, old))
    want = _sha(b"depth/a.png", b"aaaa", b"frames.json", b"{}")
    fileio._DIGESTS.clear()
    assert file_digest(d) == want
    assert not fileio._DIGESTS  # ctime is now: racily clean, not kept
    fileio._DIGESTS.clear()
    real = fileio.time.time_ns
    try:  # read as if 10 s later: kept and reused
        fileio.time.time_ns = lambda: real() + 10_000_000_000
        assert file_digest(d) == want and len(fileio._DIGESTS) == 1
        assert file_digest(d) == want
        f = d / "depth" / "a.png"
        f.write_bytes(b"bbbb")  # same size, old mtime restored: ctime still moves
        os.utime(f, ns=(old, old))
        assert file_digest(d) == _sha(b"depth/a.png", b"bbbb", b"frames.json", b"{}")
        g = tmp_path / "g"
        g.write_bytes(b"{}")
        os.replace(g, d / "frames.json")  # replaced by another file with equal bytes
        assert file_digest(d / "frames.json") == _sha(b"{}")
        (d / "frames.json").write_bytes(b"[]")
        assert file_digest(d / "frames.json") == _sha(b"[]")
    finally:
        fileio.time.time_ns = real
        fileio._DIGESTS.clear()
