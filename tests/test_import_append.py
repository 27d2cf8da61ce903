"""import-depth --append: a second sortie's depth is added to the first, fused on top of it,
and `skyplan run` replans incrementally (views far from the newly seen surface are kept).

Two TUM sequences are ray-cast from a known scene: building A with a shed B 6 m east of it.
Sortie 1 circles A's west side, sortie 2 B's east side; with depth cut at 9 m neither sees
the other's building, so B is surface that only sortie 2 observes.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import pytest
import yaml
from PIL import Image
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import tests.voxel_fixtures as vf
from skyplan.formats.depth_datasets import write_intrinsics_json, write_tum_lists
from skyplan.formats.scan import read_scan
from skyplan.formats.viewpoints import viewpoints_to_dict
from skyplan.geometry.angles import world_T_cam
from skyplan.geometry.raycast import DepthRenderer
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.manifest import read_manifest
from skyplan.steps import viewpoints as vp
from skyplan.workspace import Workspace, file_digest
from tests.util import run_cli

N = 48                                      # 90-degree cube faces, 48 x 48 pixels
K = np.array([[N / 2, 0, N / 2], [0, N / 2, N / 2], [0, 0, 1.0]])
RANGE = 9.0
A_LO, A_HI = np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 4.0])
B_LO, B_HI = np.array([9.0, -2.0, 0.0]), np.array([13.0, 2.0, 3.0])
FACES = [(h, 0.0) for h in (0, 90, 180, 270)] + [(0.0, 89.999), (0.0, -89.999)]
SETTINGS = {
    "planning": {"gsd_m": 0.0005, "voxel_size_m": 0.2, "overlap_front": 0.6,
                 "overlap_side": 0.6, "occupancy_voxel_m": 0.5},
    "viewpoints": {"coverage_samples": 4000},
    "scanner": {"max_range_m": RANGE},
    "fleet": {"drones": [{"id": "A", "airport": [-8.0, 0.0, 0.0]},
                         {"id": "B", "airport": [18.0, 0.0, 0.0]}]},
}


def _mesh():
    return vf.merge(vf.box(A_LO, A_HI), vf.box(B_LO, B_HI), vf.ground(25.0))


def write_sortie(dst, center, azimuths, radius, t0) -> int:
    """A TUM sequence: six cube faces at each pose of an arc around ``center`` (two heights)."""
    r = DepthRenderer(*_mesh())
    poses = []
    for az in np.radians(azimuths):
        for z in (2.5, 5.5):
            pos = np.array([center[0] + radius * np.cos(az), center[1] + radius * np.sin(az), z])
            poses += [world_T_cam(pos, h, p) for h, p in FACES]
    z, _ = r.render(K, np.array(poses), N, N)
    z[~np.isfinite(z) | (z > RANGE)] = 0.0
    (dst / "depth").mkdir(parents=True)
    lines, gt = [], []
    for i, (d, T) in enumerate(zip(z, poses, strict=True)):
        ts = f"{t0 + i / 30:.6f}"
        Image.fromarray(np.rint(d * 5000).astype(np.uint16)).save(dst / f"depth/{ts}.png")
        lines.append(f"{ts} depth/{ts}.png")
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        gt.append(f"{ts} " + " ".join(f"{x:.9f}" for x in (*T[:3, 3], *q)))
    write_tum_lists(dst, lines, gt)
    write_intrinsics_json(dst / "intrinsics.json", K, N, N)
    return len(poses)


def _face_points(lo, hi, n=4000):
    """Area samples of a box's walls and roof (not the bottom, which lies on the ground)."""
    p, _, nrm, _ = sample_mesh_area(*vf.box(lo, hi), n, 3)
    keep = p[:, 2] > 1e-6
    return p[keep], nrm[keep]


def _surface(ws: Workspace) -> np.ndarray:
    return np.asarray(o3d.io.read_point_cloud(str(ws.surface)).points)


def _entries(ws: Workspace) -> dict[int, dict]:
    return {e["id"]: e for e in viewpoints_to_dict(ws.load_viewpoints())["viewpoints"]}


def _artifacts(ws: Workspace) -> dict[str, bytes | str]:
    return {"scan": file_digest(ws.scan_dir), "voxels": file_digest(ws.voxels_dir),
            "viewpoints": ws.viewpoints.read_bytes(), "csv": ws.viewpoints_csv.read_bytes(),
            "map": ws.plan_map.read_bytes(), "roadmap": ws.plan_roadmap.read_bytes()}


@pytest.fixture(scope="module")
def sorties(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("append")
    n1 = write_sortie(tmp / "s1", (0.0, 0.0), np.linspace(110, 250, 7), 8.0, 0.0)
    n2 = write_sortie(tmp / "s2", (11.0, 0.0), np.linspace(-70, 70, 7), 7.0, 100.0)
    (tmp / "cfg.yaml").write_text(yaml.safe_dump(SETTINGS))
    ws = Workspace(tmp / "ws")
    run_cli("init", ws.root, "--config", tmp / "cfg.yaml", check=True)
    run_cli("import-depth", ws.root, tmp / "s1", check=True)
    run_cli("run", ws.root, "--to", "viewpoints", check=True)
    first = {"scan": read_scan(ws.scan_dir), "surface": _surface(ws), "views": _entries(ws),
             "png": {f.depth_file: ws.scan_dir.joinpath(f.depth_file).read_bytes()
                     for f in read_scan(ws.scan_dir).frames}}
    snap = tmp / "snap"
    shutil.copytree(ws.root, snap)
    app = run_cli("import-depth", ws.root, tmp / "s2", "--append", check=True)
    run = run_cli("run", ws.root, "--to", "viewpoints", check=True)
    return {"tmp": tmp, "ws": ws, "snap": snap, "n": (n1, n2), "first": first,
            "append_out": app.stderr, "run_out": run.stderr}


def test_append_continues_the_frames(sorties):
    ws, (n1, n2), first = sorties["ws"], sorties["n"], sorties["first"]
    assert f"{n2} frames appended to {n1} ({n1 + n2} in scan/)" in sorties["append_out"]
    sc = read_scan(ws.scan_dir)
    assert [f.index for f in sc.frames] == list(range(n1 + n2))
    assert len({f.depth_file for f in sc.frames}) == n1 + n2
    assert len(list((ws.scan_dir / "depth").iterdir())) == n1 + n2
    # the first sortie's frames are unchanged, byte for byte
    for f0, f in zip(first["scan"].frames, sc.frames[:n1], strict=True):
        assert f0.depth_file == f.depth_file and np.array_equal(f0.world_T_cam, f.world_T_cam)
        assert ws.scan_dir.joinpath(f.depth_file).read_bytes() == first["png"][f.depth_file]
    # the new ones sit on sortie 2's arc (7 m around B at two heights)
    pos = np.array([f.world_T_cam[:3, 3] for f in sc.frames[n1:]])
    assert np.allclose(np.linalg.norm(pos[:, :2] - [11.0, 0.0], axis=1), 7.0, atol=1e-6)
    assert np.allclose(sc.rig_poses[n1:], pos, atol=1e-6)
    assert len(sc.rig_poses) == n1 + n2 and sc.frames[-1].rig_pose == n1 + n2 - 1
    man = read_manifest(ws, "import-depth")
    assert man["frames"] == n1 + n2
    assert [s["frames"] for s in man["sorties"]] == [n1, n2]
    assert [s["first_index"] for s in man["sorties"]] == [0, n1]
    assert man["sorties"][1]["trajectory_sha256"] == file_digest(
        sorties["tmp"] / "s2" / "groundtruth.txt")


def test_fuse_uses_both_sorties(sorties):
    ws, first = sorties["ws"], sorties["first"]
    assert "▶ fuse" in sorties["run_out"] and "fresh scan" in sorties["run_out"]
    b_pts, _ = _face_points(B_LO, B_HI)
    east = b_pts[b_pts[:, 0] > B_HI[0] - 1e-6]          # the face sortie 2 looks at
    a_pts, _ = _face_points(A_LO, A_HI)
    west = a_pts[a_pts[:, 0] < A_LO[0] + 1e-6]          # the face sortie 1 looks at
    before, after = cKDTree(first["surface"]), cKDTree(_surface(ws))
    near = 2 * SETTINGS["planning"]["voxel_size_m"]
    # B was seen only by sortie 2: nothing of it before, its east face after
    assert not (before.query(b_pts)[0] < near).any()
    assert (after.query(east)[0] < near).mean() > 0.95
    # and sortie 1's surface is still there
    assert (before.query(west)[0] < near).mean() > 0.95
    assert (after.query(west)[0] < near).mean() > 0.95


def test_replan_keeps_views_away_from_the_new_surface(sorties):
    ws, views0 = sorties["ws"], sorties["first"]["views"]
    d = ws.load_viewpoints().meta["replan"]
    assert d["mode"] == "incremental" and d["kept"] > 0 and d["added"] > 0
    assert (f"{d['kept']} kept, {d['removed']} removed, {d['added']} added"
            in sorties["run_out"])
    after = _entries(ws)
    b_pts, _ = _face_points(B_LO, B_HI)
    reach = vp.standoff(ws.load_config())["range_limit_m"]
    dist = cKDTree(b_pts).query(np.array([e["position"] for e in views0.values()]))[0]
    far = [i for i, dd in zip(views0, dist, strict=True) if dd > reach]
    assert len(far) > 0.8 * len(views0)
    kept = [i for i in far if after.get(i) == views0[i]]
    assert len(kept) >= 0.8 * len(far), (len(kept), len(far))
    # the new views look at what sortie 2 saw first: B and the ground around it
    tgt = np.array([after[i]["target"] for i in d["added_ids"]])
    assert (cKDTree(sorties["first"]["surface"]).query(tgt)[0] > 1.0).mean() > 0.95
    on_b = np.all((tgt > B_LO - 0.5) & (tgt < B_HI + 0.5), axis=1) & (tgt[:, 2] > 0.3)
    assert on_b.sum() >= 10


def test_append_rerun_is_byte_identical(sorties):
    ws = Workspace(sorties["tmp"] / "again")
    shutil.copytree(sorties["snap"], ws.root)
    run_cli("import-depth", ws.root, sorties["tmp"] / "s2", "--append", check=True)
    run_cli("run", ws.root, "--to", "viewpoints", check=True)
    assert _artifacts(ws) == _artifacts(sorties["ws"])


def _refused(ws: Workspace, src, text: str) -> None:
    before = {p: file_digest(ws.root / p) for p in ("scan", "manifests") if (ws.root / p).exists()}
    r = run_cli("import-depth", ws.root, src, "--append")
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert text in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert "--append" in r.stderr and str(ws.scan_frames) in r.stderr
    assert {p: file_digest(ws.root / p) for p in before} == before
    assert ws.scan_dir.exists() == ("scan" in before)
    assert not [p for p in ws.root.iterdir() if p.name.startswith(".")]


def test_incompatible_appends_are_refused(sorties):
    tmp, s1, s2 = sorties["tmp"], sorties["tmp"] / "s1", sorties["tmp"] / "s2"
    ws = Workspace(tmp / "refuse")
    shutil.copytree(sorties["snap"], ws.root)
    # the same sortie twice
    _refused(ws, s1, "this trajectory is in scan/ already (sortie 1")
    # the scanner range changed since the first import: its frames were cut to another range
    cfg = yaml.safe_load(ws.config_path.read_text())
    cfg["scanner"]["max_range_m"] = 12.0
    ws.config_path.write_text(yaml.safe_dump(cfg))
    _refused(ws, s2, "scan/ was cut to 9 m, the scanner range is now 12 m")
    shutil.copy(sorties["snap"] / "skyplan.yaml", ws.config_path)
    # a scan/ edited after the import
    idx = json.loads(ws.scan_frames.read_text())
    ws.scan_frames.write_text(json.dumps({**idx, "frames": idx["frames"][:-1]}))
    _refused(ws, s2, "scan/ differs from what import-depth wrote")
    shutil.copy(sorties["snap"] / "scan" / "frames.json", ws.scan_frames)
    # a simulated scan owns the stage (`skyplan scan` ran after the import)
    man = read_manifest(ws, "import-depth")
    ws.manifest_path("scan").write_text(json.dumps(
        {**man, "step": "scan", "finished_at": "2999-01-01T00:00:00+0000"}))
    _refused(ws, s2, "scan/ was made by `skyplan scan`, not imported")
    ws.manifest_path("scan").unlink()
    # nothing to append to
    empty = Workspace(tmp / "empty")
    run_cli("init", empty.root, "--config", tmp / "cfg.yaml", check=True)
    _refused(empty, s2, "there is no scan to add to")
    # after every refusal the workspace still takes the sortie
    assert run_cli("import-depth", ws.root, s2, "--append").returncode == 0
