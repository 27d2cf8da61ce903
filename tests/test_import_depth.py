"""import-depth: TUM and Open3D sequences written from a known scene come back unchanged."""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.scan import read_scan
from skyplan.geometry.angles import world_T_cam
from skyplan.geometry.raycast import DepthRenderer
from skyplan.manifest import read_manifest
from skyplan.scenes import get_scene
from skyplan.steps import import_depth
from skyplan.workspace import Workspace, file_digest
from tests.util import run_cli

W, H = 64, 48
K = np.array([[50.0, 0, 31.5], [0, 52.0, 23.5], [0, 0, 1]])


@pytest.fixture(scope="module")
def rendered():
    """Five views of the pavilion (true z-depth, poses)."""
    s = get_scene("pavilion")
    r = DepthRenderer(s.vertices, s.triangles)
    poses = []
    for i, h in enumerate(np.linspace(0, 288, 5)):
        a = np.radians(90 - h)
        pos = np.array([-9 * np.cos(a), -9 * np.sin(a), 2.0 + 0.5 * i])
        poses.append(world_T_cam(pos, h, -10.0))
    poses = np.array(poses)
    z, _ = r.render(K, poses, W, H)
    z[~np.isfinite(z) | (z > 12.0)] = 0.0
    return z, poses


def write_tum(root, z, poses, scale=5000.0):
    (root / "depth").mkdir(parents=True)
    lines, gt = [], []
    for i, (d, T) in enumerate(zip(z, poses, strict=True)):
        ts = 100.0 + i / 30.0
        name = f"depth/{ts:.6f}.png"
        Image.fromarray(np.rint(d * scale).astype(np.uint16)).save(root / name)
        lines.append(f"{ts:.6f} {name}")
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        for dt, off in ((-0.011, 0.3), (0.004, 0.0), (0.014, -0.3)):  # nearest is the true one
            t = T[:3, 3] + off
            gt.append(f"{ts + dt:.4f} " + " ".join(f"{x:.9f}" for x in (*t, *q)))
    (root / "depth.txt").write_text("# depth maps\n# timestamp filename\n" + "\n".join(lines))
    (root / "groundtruth.txt").write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(gt))
    (root / "intr.json").write_text(json.dumps(
        {"width": W, "height": H, "intrinsic_matrix": K.T.ravel().tolist()}))


def write_open3d(root, z, poses, scale=1000.0):
    (root / "depth").mkdir(parents=True)
    traj = o3d.camera.PinholeCameraTrajectory()
    params = []
    for i, (d, T) in enumerate(zip(z, poses, strict=True)):
        Image.fromarray(np.rint(d * scale).astype(np.uint16)).save(root / f"depth/{i:05d}.png")
        p = o3d.camera.PinholeCameraParameters()
        p.intrinsic = o3d.camera.PinholeCameraIntrinsic(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        p.extrinsic = np.linalg.inv(T)  # Open3D keeps world-to-camera; the .log has its inverse
        params.append(p)
    traj.parameters = params
    assert o3d.io.write_pinhole_camera_trajectory(str(root / "trajectory.log"), traj)
    assert o3d.io.write_pinhole_camera_intrinsic(str(root / "intrinsic.json"),
                                                 params[0].intrinsic)


def new_ws(path) -> Workspace:
    ws = Workspace(path)
    ws.root.mkdir(parents=True)
    ws.save_config(SkyplanConfig())
    return ws


def check_same(ws, z, poses):
    sc = read_scan(ws.scan_dir)
    assert len(sc.frames) == len(z)
    for f, d, T in zip(sc.frames, z, poses, strict=True):
        assert np.allclose(f.K, K) and (f.width, f.height) == (W, H)
        assert np.allclose(f.world_T_cam, T, atol=1e-6)
        got = sc.load_depth(f)
        assert np.array_equal(got > 0, d > 0)
        assert np.abs(got - d).max() <= 0.0008  # 1 mm PNGs
    assert np.allclose(sc.rig_poses, poses[:, :3, 3], atol=1e-6)


def test_tum_round_trip(tmp_path, rendered):
    z, poses = rendered
    write_tum(tmp_path / "tum", z, poses)
    ws = new_ws(tmp_path / "ws")
    r = run_cli("import-depth", ws.root, tmp_path / "tum", "--intrinsics",
                tmp_path / "tum" / "intr.json", check=True)
    assert "5 frames" in r.stderr and "tum" in r.stderr
    check_same(ws, z, poses)
    man = read_manifest(ws, "import-depth")
    assert man["layout"] == "tum" and man["frames"] == 5


def test_open3d_round_trip(tmp_path, rendered):
    z, poses = rendered
    write_open3d(tmp_path / "o3d", z, poses)
    ws = new_ws(tmp_path / "ws")
    res = import_depth.run(ws, tmp_path / "o3d", layout="auto")
    assert res.layout == "open3d" and res.frames == 5
    check_same(ws, z, poses)


@pytest.fixture()
def good(tmp_path, rendered):
    """A workspace with an imported scan, plus fresh TUM and Open3D folders to break."""
    z, poses = rendered
    write_tum(tmp_path / "tum", z, poses)
    write_open3d(tmp_path / "o3d", z, poses)
    ws = new_ws(tmp_path / "ws")
    import_depth.run(ws, tmp_path / "tum", intrinsics=tmp_path / "tum" / "intr.json")
    return ws, tmp_path


def _expect(ws, before, msg, where, **kw):
    with pytest.raises(InputError) as err:
        import_depth.run(ws, **kw)
    text = str(err.value)
    assert msg in text and str(where) in text, text
    assert file_digest(ws.scan_dir) == before
    assert sorted(p.name for p in ws.root.iterdir()) == ["manifests", "scan", "skyplan.yaml"]


def test_bad_inputs_leave_scan_untouched(good):
    ws, tmp = good
    before = file_digest(ws.scan_dir)
    tum, o3 = tmp / "tum", tmp / "o3d"
    intr = tum / "intr.json"
    depth = sorted((tum / "depth").glob("*.png"))
    gt_lines = (tum / "groundtruth.txt").read_text().splitlines()

    def fresh(name):
        dst = tmp / name
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(tum if name.startswith("t") else o3, dst)
        return dst

    # missing depth file
    t = fresh("t_missing")
    (t / "depth" / depth[2].name).unlink()
    _expect(ws, before, "missing depth image", depth[2].name, src=t, intrinsics=intr)
    # unreadable depth file
    t = fresh("t_broken")
    (t / "depth" / depth[1].name).write_bytes(b"not a png")
    _expect(ws, before, "unreadable depth image", depth[1].name, src=t, intrinsics=intr)
    # non-finite pose (line 3 of groundtruth.txt is the true pose of frame 0)
    t = fresh("t_nan")
    bad = list(gt_lines)
    bad[2] = bad[2].rsplit(" ", 1)[0] + " nan"
    (t / "groundtruth.txt").write_text("\n".join(bad))
    _expect(ws, before, "not finite", "groundtruth.txt:3", src=t, intrinsics=intr)
    # non-rigid pose: quaternion of norm 2
    t = fresh("t_scaled")
    bad = list(gt_lines)
    parts = bad[2].split()
    parts[4:8] = [str(2 * float(x)) for x in parts[4:8]]
    bad[2] = " ".join(parts)
    (t / "groundtruth.txt").write_text("\n".join(bad))
    _expect(ws, before, "not rigid", "groundtruth.txt:3", src=t, intrinsics=intr)
    # non-rigid pose in an Open3D .log (rotation scaled by 1.5)
    o = fresh("o_scaled")
    log = (o / "trajectory.log").read_text().splitlines()
    row = [float(x) for x in log[1].split()]
    log[1] = " ".join(str(1.5 * x) for x in row[:3]) + f" {row[3]}"
    (o / "trajectory.log").write_text("\n".join(log) + "\n")
    _expect(ws, before, "not rigid", "trajectory.log", src=o)
    # intrinsics that do not match the image size (the Freiburg 1 default is 640x480)
    _expect(ws, before, "640x480", depth[0].name, src=tum)
    # intrinsics that do not fit their own image size
    wrong = tmp / "wrong.json"
    wrong.write_text(json.dumps({"width": W, "height": H, "fx": 50, "fy": 50, "cx": 90,
                                 "cy": 20}))
    _expect(ws, before, "intrinsics do not fit", "wrong.json", src=tum, intrinsics=wrong)
    # wrong depth scale: every depth beyond range
    _expect(ws, before, "wrong depth scale", "tum", src=tum, intrinsics=intr, depth_scale=50.0)
    # zero valid pixels in every frame
    t = fresh("t_zero")
    for p in (t / "depth").glob("*.png"):
        Image.fromarray(np.zeros((H, W), np.uint16)).save(p)
    _expect(ws, before, "zero valid pixels in every frame", "t_zero", src=t, intrinsics=intr)
    # depth images and poses that do not pair up
    o = fresh("o_count")
    sorted((o / "depth").glob("*.png"))[-1].unlink()
    _expect(ws, before, "4 depth images but 5 trajectory poses", "trajectory.log", src=o)


def test_bad_input_cli_one_line(good):
    ws, tmp = good
    before = file_digest(ws.scan_dir)
    r = run_cli("import-depth", ws.root, tmp / "tum", "--depth-scale", "50",
                "--intrinsics", tmp / "tum" / "intr.json")
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    assert "wrong depth scale" in r.stderr and "--depth-scale" in r.stderr
    assert file_digest(ws.scan_dir) == before


def test_library_writers_round_trip_a_scan(tmp_path, rendered):
    """write_tum / write_open3d export a scan/ that import-depth reads back unchanged."""
    from skyplan.formats.depth_datasets import write_open3d as export_o3d
    from skyplan.formats.depth_datasets import write_tum as export_tum

    z, poses = rendered
    write_open3d(tmp_path / "src", z, poses)
    ws = new_ws(tmp_path / "ws")
    import_depth.run(ws, tmp_path / "src")
    scan0 = read_scan(ws.scan_dir)
    for name, export in (("tum", export_tum), ("o3d", export_o3d)):
        export(scan0, tmp_path / f"out_{name}")
        ws2 = new_ws(tmp_path / f"ws_{name}")
        res = import_depth.run(ws2, tmp_path / f"out_{name}")  # TUM: finds intrinsics.json
        assert res.layout == ("tum" if name == "tum" else "open3d")
        check_same(ws2, z, poses)
