"""The simulated scanning ball: safe path, depth that matches ground truth within the noise."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from skyplan.config import SkyplanConfig
from skyplan.formats.scan import read_scan
from skyplan.geometry import stereo
from skyplan.manifest import read_manifest
from skyplan.scenes import get_scene, install_scene
from skyplan.steps import scan
from skyplan.workspace import Workspace, file_digest
from tests.util import run_cli


def small_cfg(**scan_over) -> SkyplanConfig:
    cfg = SkyplanConfig()
    cfg.scanner.face_resolution_px = 32
    cfg.scanner.disparity_sigma_px = 0.5
    cfg.scan.spacing_m = 5.0
    cfg.scan.ring_step_m = 4.0
    cfg.scan.outer_rings = 1
    for k, v in scan_over.items():
        setattr(cfg.scan, k, v)
    return cfg


def make_ws(path, scene, cfg) -> Workspace:
    ws = Workspace(path)
    ws.root.mkdir(parents=True)
    ws.save_config(cfg)
    install_scene(ws, get_scene(scene) if isinstance(scene, str) else scene, cfg.seed)
    return ws


def gt_scene(scene):
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                     o3d.core.Tensor(scene.triangles.astype(np.uint32)))
    return rc


@pytest.fixture(scope="module")
def complex_scan(tmp_path_factory):
    cfg = small_cfg()
    ws = make_ws(tmp_path_factory.mktemp("scan") / "ws", "complex", cfg)
    res = scan.run(ws, cfg)
    return ws, cfg, res


def test_scan_path_keeps_safety_distance(complex_scan):
    ws, cfg, res = complex_scan
    sc = read_scan(ws.scan_dir)
    rc = gt_scene(get_scene("complex"))
    path = sc.rig_poses
    # independent dense check of the flown polyline, 5 cm steps
    seg = np.diff(path, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / 0.05).astype(int))
    pts = np.concatenate([path[i] + seg[i] * np.linspace(0, 1, k, endpoint=False)[:, None]
                          for i, k in enumerate(n)] + [path[-1:]])
    d = rc.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    assert d.min() >= cfg.drone.safety_distance_m
    cams = np.array([f.world_T_cam[:3, 3] for f in sc.frames])
    dc = rc.compute_distance(o3d.core.Tensor(cams.astype(np.float32))).numpy()
    assert dc.min() >= cfg.drone.safety_distance_m + cfg.scan.clearance_margin_m - 1e-3
    assert np.all(cams[:, 2] >= cfg.drone.min_altitude_m)
    # the path goes low, into the courtyards and out to the outer ring
    assert {"low", "ring", "outer", "overhead", "descent"} <= set(res.kinds)
    in_court = ((cams[:, 0] > -15) & (cams[:, 0] < -3) & (np.abs(cams[:, 1]) < 8)
                & (cams[:, 2] < 9.0))
    assert in_court.any()
    assert cams[:, 2].min() < 3.0  # low passes see under the overhangs
    assert res.frames == 6 * res.poses == len(sc.frames)
    assert 0.05 < res.valid_fraction < 0.9
    man = read_manifest(ws, "scan")
    assert man["frames"] == res.frames and "scan" in man["outputs"]


def _gt_depth(rc, f):
    u, v = np.meshgrid(np.arange(f.width) + 0.5, np.arange(f.height) + 0.5)  # pixel centres
    d_cam = np.stack([(u - f.K[0, 2]) / f.K[0, 0], (v - f.K[1, 2]) / f.K[1, 1],
                      np.ones(u.shape)], -1).reshape(-1, 3)
    R, t = f.world_T_cam[:3, :3], f.world_T_cam[:3, 3]
    dw = d_cam @ R.T
    norm = np.linalg.norm(dw, axis=1, keepdims=True)
    rays = np.concatenate([np.broadcast_to(t, dw.shape), dw / norm], 1).astype(np.float32)
    hit = rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return (hit / norm[:, 0]).reshape(f.height, f.width)  # ray length -> z-depth


def test_depth_matches_ground_truth_within_noise(complex_scan):
    ws, cfg, _ = complex_scan
    sc = read_scan(ws.scan_dir)
    rc = gt_scene(get_scene("complex"))
    meas, true, free, true_all, valid_all = [], [], [], [], []
    for f in sc.frames[::3]:
        d, nr = sc.load_depth_and_no_return(f)
        z = _gt_depth(rc, f)
        m = d > 0
        meas.append(d[m])
        true.append(z[m])
        free.append(nr.ravel())
        valid_all.append(m.ravel())
        true_all.append(z.ravel())
    meas, true = np.concatenate(meas), np.concatenate(true)
    free, true_all = np.concatenate(free), np.concatenate(true_all)
    valid_all = np.concatenate(valid_all)
    assert np.isfinite(true).mean() > 1 - 1e-5  # every valid pixel hits the GT mesh
    meas, true = meas[np.isfinite(true)], true[np.isfinite(true)]
    assert meas.min() >= cfg.scanner.min_range_m - 0.3
    assert meas.max() <= cfg.scanner.max_range_m
    r = (meas - true) / stereo.depth_sigma(true, cfg.scanner)
    ok = true > 1.5  # where the noise dwarfs the 1 mm quantisation
    assert abs(r[ok].mean()) < 0.05
    assert 0.9 < r[ok].std() < 1.1
    assert (np.abs(r[ok]) > 5).mean() < 1e-3
    # noise grows as z^2: slope of log(std) against log(z) is about 2
    edges = np.array([2.0, 3.0, 4.5, 6.5, 9.0, 13.0])
    zc, sd = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        k = (true >= a) & (true < b)
        assert k.sum() > 200
        zc.append(np.sqrt(a * b))
        sd.append((meas - true)[k].std())
    slope = np.polyfit(np.log(zc), np.log(sd), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.2)  # sigma_z grows as z^2
    # no-return pixels see nothing within range; dropouts near the configured rate
    far = ~np.isfinite(true_all[free]) | (true_all[free] > cfg.scanner.max_range_m - 0.01)
    assert far.mean() > 1 - 1e-5
    in_range = np.isfinite(true_all) & (true_all >= cfg.scanner.min_range_m) & (
        true_all <= cfg.scanner.max_range_m - 1.0)
    lost = 1 - valid_all[in_range].mean()
    assert in_range.sum() > 10000 and 0.01 < lost < 0.03  # dropout is 2 %


def test_stereo_model_seeded_and_limits():
    cfg = SkyplanConfig()
    z = np.array([[0.3, 2.0, 5.0, 14.0, 20.0, np.inf]] * 2000)
    a = stereo.simulate(z, cfg.scanner, np.random.default_rng(1))
    b = stereo.simulate(z, cfg.scanner, np.random.default_rng(1))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    d, nr = a
    assert np.all(d[:, 0] == 0) and not nr[:, 0].any()  # too close: no information
    assert np.all(d[:, 4:] == 0)
    assert nr[:, 4:].mean() > 0.95 and not nr[:, 1:4].any()
    assert 0.01 < (d[:, 1] == 0).mean() < 0.04  # dropout 2 %
    assert np.isclose(stereo.depth_sigma(6.0, cfg.scanner),
                      36 / (cfg.scanner.stereo_focal_px * 0.12) * 0.15)


def test_scan_imported_large_mesh_and_cli(tmp_path):
    # an unseen 'building' mesh of 120 m x 80 m x 30 m: rings scale from its bounding box
    m = o3d.geometry.TriangleMesh.create_box(120.0, 80.0, 30.0)
    path = tmp_path / "block.stl"
    m.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(path), m)
    ws = tmp_path / "ws"
    cfgfile = tmp_path / "cfg.yaml"
    cfgfile.write_text("scanner: {face_resolution_px: 16}\nscan: {max_poses: 120}\n")
    run_cli("init", ws, "--scene", path, "--config", cfgfile, check=True)
    r = run_cli("scan", ws, check=True)
    assert "poses" in r.stderr and "valid" in r.stderr
    sc = read_scan(ws / "scan")
    poses = sorted({f.rig_pose for f in sc.frames})
    assert 10 < len(poses) <= 120
    rc = gt_scene(get_scene(path))
    d = rc.compute_distance(o3d.core.Tensor(sc.rig_poses.astype(np.float32))).numpy()
    assert d.min() >= 1.5
    before = file_digest(ws / "scan")
    # a workspace without a scene cannot be scanned; scan/ stays as it was
    (ws / "scene" / "gt_mesh.ply").unlink()
    r = run_cli("scan", ws)
    assert r.returncode != 0 and "gt_mesh.ply" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert file_digest(ws / "scan") == before


def test_make_safe_pushes_out_detours_and_refuses():
    from skyplan.errors import SafetyError
    from skyplan.geometry.explore import ExplorationPath, make_safe
    from skyplan.geometry.raycast import DepthRenderer

    box = o3d.geometry.TriangleMesh.create_box(10.0, 10.0, 5.0)
    geo = DepthRenderer(np.asarray(box.vertices), np.asarray(box.triangles))
    cfg = SkyplanConfig()
    p = np.array([[-6.0, 5.0, 2.0], [-1.0, 5.0, 2.0], [16.0, 5.0, 2.0]])
    path = ExplorationPath(positions=p, render=np.ones(3, bool), kind=["ring"] * 3,
                           headings=np.zeros(3))
    safe = make_safe(path, geo, cfg, z_safe=9.0)
    assert safe.min_clearance_m >= cfg.drone.safety_distance_m
    assert np.isclose(geo.distance(safe.positions[safe.render])[1], 1.8, atol=0.01)  # pushed
    assert (~safe.render).sum() == 2 and np.all(safe.positions[~safe.render][:, 2] == 9.0)
    with pytest.raises(SafetyError, match="comes"):
        make_safe(path, geo, cfg, z_safe=4.0)  # a detour at 4 m still crosses the box


def test_depth_png_codec_is_standard_png(tmp_path):
    """The frames the scan writes decode with PIL (an independent PNG decoder) to the same
    uint16 pixels; the reader reads PIL's own (filtered) PNGs and ours alike."""
    import io

    from PIL import Image

    from skyplan.formats.scan import png16_bytes, read_depth_png

    rng = np.random.default_rng(4)
    for shape in [(64, 64), (1, 1), (3, 7), (40, 129)]:
        a = rng.integers(0, 65536, shape, dtype=np.uint16)
        a[: shape[0] // 2] = 0  # runs of zeros, as a depth image has
        ours = png16_bytes(a)
        back = np.asarray(Image.open(io.BytesIO(ours)))
        assert back.dtype == np.uint16 and np.array_equal(back, a)
        (tmp_path / "ours.png").write_bytes(ours)
        Image.fromarray(a).save(tmp_path / "pil.png", compress_level=6)
        for name in ("ours.png", "pil.png"):
            got = read_depth_png(tmp_path / name)
            assert got.dtype == np.uint16 and np.array_equal(got, a)
    bad = bytearray(png16_bytes(np.ones((4, 4), np.uint16)))
    bad[40] ^= 0xFF  # inside IDAT: the CRC fails, PIL is asked and refuses
    (tmp_path / "bad.png").write_bytes(bytes(bad))
    with pytest.raises((OSError, ValueError, SyntaxError)):
        read_depth_png(tmp_path / "bad.png")


def test_scan_index_text_is_the_same_json(tmp_path):
    """frames.json (one frame per line) parses to what the indented writer would have written
    and reads back frame for frame."""
    import json

    from skyplan.fileio import json_text
    from skyplan.formats.scan import DepthFrame, ScanSet, write_scan_index

    rng = np.random.default_rng(2)
    K = np.array([[32.0, 0, 32], [0, 32.0, 32], [0, 0, 1]])
    frames = [DepthFrame(index=i, depth_file=f"depth/{i:06d}.png", width=64, height=64, K=K,
                         world_T_cam=np.eye(4) + np.pad(rng.random((3, 1)), ((0, 1), (3, 0))),
                         rig_pose=i // 6 if i % 5 else None) for i in range(13)]
    scan = ScanSet(root=tmp_path, frames=frames, no_return_value=65535,
                   rig_poses=rng.random((3, 3)) * 100)
    write_scan_index(scan)
    text = (tmp_path / "frames.json").read_text()
    lines = text.splitlines()
    assert sum(ln.startswith('  {"index": ') for ln in lines) == 13  # a line per frame
    assert sum(ln.startswith("  [") for ln in lines) == 3  # and per rig pose
    back = read_scan(tmp_path)
    assert [f.index for f in back.frames] == list(range(13))
    assert all(np.array_equal(a.world_T_cam, np.asarray(f.world_T_cam).round(9))
               and a.rig_pose == f.rig_pose for a, f in zip(back.frames, frames, strict=True))
    data = json.loads(text)
    assert json.loads(json_text(data)) == data and data["no_return_value"] == 65535
