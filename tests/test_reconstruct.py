"""`skyplan reconstruct` and `skyplan evaluate` end to end on a tiny textured scene.

Scene: an asymmetric pair of boxes (2 x 1.6 x 1.8 m overall) on a 12 m ground square, photographed
from two orbits (36 photos, 400 x 267 px). Stated tolerances: >= 34 of 36 images register;
geo-registered camera centres within 5 cm of the planned positions (1.2 % of the 4.5 m orbit
radius); median distance of reconstructed points to the GT mesh below 2 cm (0.5 % of the 4 m
object, 0.17 % of the scene).
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import pycolmap
import pytest
from PIL import Image

from skyplan.formats.images import PoseRecord, read_poses
from skyplan.steps import capture
from skyplan.workspace import Workspace
from tests.photo_scene import install_test_scene, orbit_routes, small_config
from tests.util import run_cli

CONTRACT_KEYS = {"tau_m", "error_mean_m", "error_median_m", "error_p90_m", "accuracy",
                 "completeness", "fscore", "registered_images", "captured_images",
                 "mean_reprojection_error_px", "per_region", "histogram"}


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    ws = Workspace(tmp_path_factory.mktemp("rec") / "ws")
    cfg = small_config(400)
    ws.root.mkdir()
    ws.save_config(cfg)
    install_test_scene(ws)
    orbit_routes(ws)
    capture.run(ws, cfg)
    return ws


def _centre_errors(model_dir, poses) -> np.ndarray:
    rec = pycolmap.Reconstruction(str(model_dir))
    planned = {p.image: p.centre for p in poses}
    return np.array([np.linalg.norm(rec.images[i].projection_center() - planned[rec.images[i]
                                                                                  .name])
                     for i in rec.reg_image_ids()])


def _median_mesh_distance(ws: Workspace, points_path) -> float:
    mesh = o3d.t.io.read_triangle_mesh(str(ws.gt_mesh))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    pts = np.asarray(o3d.io.read_point_cloud(str(points_path)).points, dtype=np.float32)
    return float(np.median(scene.compute_distance(o3d.core.Tensor(pts)).numpy()))


def _completeness(points_path, tau: float) -> dict[str, float]:
    """Fraction of GT samples (per box region) within ``tau`` of a reconstructed point."""
    from scipy.spatial import cKDTree

    from skyplan.geometry.sampling import sample_mesh_area
    from tests.photo_scene import LABELS, scene_mesh

    v, t, lab = scene_mesh()
    tree = cKDTree(np.asarray(o3d.io.read_point_cloud(str(points_path)).points))
    out = {}
    for li in (1, 2):
        p = sample_mesh_area(v, t[lab == li], 20000, seed=0)[0]
        out[LABELS[li]] = float((tree.query(p)[0] < tau).mean())
    return out


@pytest.mark.slow
def test_reconstruct_and_evaluate_end_to_end(photos):
    ws = photos
    proc = run_cli("reconstruct", ws.root)
    assert proc.returncode == 0, proc.stderr
    assert "dense (cpu)" in proc.stdout + proc.stderr or pycolmap.has_cuda
    rep = json.loads(ws.sfm_report.read_text())
    assert rep["captured_images"] == 36
    assert rep["registered_images"] >= 34
    assert rep["georegistered"] and rep["positions_source"] == "poses.json"
    assert rep["matching"] == "exhaustive" and rep["mapper"] == "incremental"
    assert rep["mean_reprojection_error_px"] < 1.5
    # the prior check ran: nothing misplaced on this scene, and nothing left misplaced
    pc = rep["prior_check"]
    assert pc["dropped"] == 0 and pc["misplaced_after"] == 0 and "prior_check_s" in rep["timings_s"]
    assert rep["registered_consistent"] == rep["registered_images"]
    assert (ws.sfm_database).exists() and (ws.sfm_model / "images.bin").exists()
    colmap_log = ws.log_path("colmap")   # COLMAP's own log is kept, beside the step's
    assert "Registering image" in colmap_log.read_text() and ws.log_path("reconstruct").exists()
    # independent checks against the plan and the ground truth
    err = _centre_errors(ws.sfm_model, read_poses(ws.poses))
    assert len(err) == rep["registered_images"] and err.max() < 0.05
    assert _median_mesh_distance(ws, ws.sfm_points) < 0.02
    # the CPU dense model against the ground truth: accurate, and complete on the boxes
    assert rep["dense"]["ok"] and rep["dense"]["method"] == "cpu"
    assert {"stereo_s", "consistency_s", "fusion_s", "mesh_s"} <= set(rep["dense"]["timings_s"])
    assert rep["dense"]["peak_rss_mib"] > 0
    assert _median_mesh_distance(ws, ws.sfm_dense) < 0.02
    comp = _completeness(ws.sfm_dense, 0.05)
    assert comp["facade"] > 0.6 and comp["roof"] > 0.8, comp
    mesh = o3d.io.read_triangle_mesh(str(ws.sfm_mesh))
    assert len(mesh.triangles) > 1000

    proc = run_cli("evaluate", ws.root)
    assert proc.returncode == 0, proc.stderr
    ev = json.loads(ws.eval_report.read_text())
    assert CONTRACT_KEYS <= set(ev)
    assert ev["registered_images"] == rep["registered_images"] and ev["captured_images"] == 36
    assert ev["model"] == "dense" and ev["model_ply"] == "dense.ply"
    assert ev["accuracy"] > 0.9 and ev["error_median_m"] < ev["tau_m"]
    assert ev["point_to_mesh"]["median_m"] < 0.02
    assert {"ground", "facade", "roof"} <= set(ev["per_region"])
    assert ev["per_region"]["facade"]["completeness"] > 0.5
    assert sum(ev["histogram"]["counts"]) == ev["points"]["recon_voxel"]
    assert ws.eval_histogram.exists() and ws.eval_error_cloud.exists()
    assert ws.eval_error_png.exists()


@pytest.mark.slow
def test_reconstruct_user_folder_with_exif_only(photos, tmp_path):
    """A user's folder: JPEGs with EXIF focal length and GPS, no poses, no scene."""
    folder = tmp_path / "my photos"
    folder.mkdir()
    poses = read_poses(photos.poses)
    for p in poses[20:]:  # the upper orbit (16 photos), renamed like a camera would
        shutil.copy(photos.images_dir / p.image, folder / f"DSC{p.viewpoint_id:04d}.JPG")
    ws = Workspace(tmp_path / "ws")
    assert run_cli("init", ws.root).returncode == 0
    cfg = ws.load_config()
    cfg.reconstruct.exhaustive_max_images = 10  # 16 photos: spatial matching from EXIF GPS
    cfg.reconstruct.spatial_neighbors = 8
    ws.save_config(cfg)
    proc = run_cli("reconstruct", ws.root, "--images", folder)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(ws.sfm_report.read_text())
    assert rep["matching"] == "spatial"
    assert rep["captured_images"] == 16 and rep["registered_images"] >= 15
    assert rep["positions_source"] == "exif-gps" and rep["georegistered"]
    assert rep["cameras"][0]["focal_source"] == "exif"
    for p in poses:
        p.image = f"DSC{p.viewpoint_id:04d}.JPG"
    err = _centre_errors(ws.sfm_model, poses)
    assert err.max() < 0.05


def _one_line_failure(proc, *words):
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()      # progress/info lines come first (stderr)
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in errors[0], errors[0]


def test_reconstruct_bad_inputs(tmp_path):
    ws = Workspace(tmp_path / "ws")
    assert run_cli("init", ws.root).returncode == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no photos here")
    _one_line_failure(run_cli("reconstruct", ws.root, "--images", empty), "no images")
    _one_line_failure(run_cli("reconstruct", ws.root), "image folder not found")
    broken = tmp_path / "broken"
    broken.mkdir()
    Image.new("RGB", (64, 48), (90, 120, 30)).save(broken / "a.jpg")
    (broken / "b.jpg").write_bytes(b"\xff\xd8\xff\xe0 this is not a jpeg")
    _one_line_failure(run_cli("reconstruct", ws.root, "--images", broken), "unreadable image",
                      "b.jpg")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    Image.new("RGB", (64, 48)).save(mixed / "a.jpg")
    Image.new("RGB", (80, 48)).save(mixed / "b.jpg")
    _one_line_failure(run_cli("reconstruct", ws.root, "--images", mixed), "different sizes",
                      "camera information")
    flat = tmp_path / "flat"
    flat.mkdir()
    rng = np.random.default_rng(0)
    for i in range(6):  # featureless photos: nothing can register
        Image.new("RGB", (120, 80), tuple(int(c) for c in rng.integers(0, 255, 3))).save(
            flat / f"{i}.jpg")
    _one_line_failure(run_cli("reconstruct", ws.root, "--images", flat),
                      "only 0 of 6 images registered", "texture")
    noise = tmp_path / "noise"
    noise.mkdir()
    for i in range(6):  # textured but unrelated photos: features, no overlap
        arr = rng.integers(0, 255, (60, 90, 3), dtype=np.uint8).repeat(2, 0).repeat(2, 1)
        Image.fromarray(arr).save(noise / f"{i}.jpg")
    _one_line_failure(run_cli("reconstruct", ws.root, "--images", noise),
                      "of 6 images registered", "overlap")
    assert not ws.sfm_dir.exists()  # no partial output from any failure


def test_matching_rule_and_colmap_options():
    from skyplan.config import SkyplanConfig
    from skyplan.errors import InputError
    from skyplan.recon.sparse import colmap_options
    from skyplan.steps.reconstruct import choose_matching

    cfg = SkyplanConfig()
    assert choose_matching(cfg, 60, True) == "exhaustive"
    assert choose_matching(cfg, 61, True) == "spatial"
    assert choose_matching(cfg, 61, False) == "sequential"
    assert choose_matching(cfg, 61, True, has_plan=True) == "viewgraph"
    assert choose_matching(cfg, 60, True, has_plan=True) == "exhaustive"
    cfg.reconstruct.matching = "spatial"
    with pytest.raises(InputError, match="positions"):
        choose_matching(cfg, 10, False)
    cfg.reconstruct.matching = "viewgraph"
    with pytest.raises(InputError, match="planned poses"):
        choose_matching(cfg, 100, True, has_plan=False)
    cfg.reconstruct.matching = "sequential"
    assert choose_matching(cfg, 10, True) == "sequential"
    cfg.seed = 11
    o = colmap_options(cfg, 40)
    assert o["extraction"].num_threads == 2 and o["matching"].num_threads == 2
    assert o["incremental"].random_seed == 11 and o["incremental"].mapper.random_seed == 11
    assert o["global"].random_seed == 11 and o["verification"].ransac.random_seed == 11
    assert o["spatial"].max_num_neighbors == cfg.reconstruct.spatial_neighbors
    assert o["sequential"].overlap == cfg.reconstruct.sequential_overlap
    assert o["incremental"].use_prior_position == cfg.reconstruct.use_pose_priors
    cfg.reconstruct.abs_pose_min_num_inliers, cfg.reconstruct.abs_pose_min_inlier_ratio = 21, 0.2
    m = colmap_options(cfg, 40)["incremental"].mapper
    assert m.abs_pose_min_num_inliers == 21 and np.isclose(m.abs_pose_min_inlier_ratio, 0.2)
    from skyplan.recon.sparse import feature_count

    # sized to the photo at the sparse scale (one feature per 300 px, 1024..4096)
    assert feature_count(cfg, 594, 396) == 1024
    assert feature_count(cfg, 1188, 792) == round(1188 * 792 / 300)
    assert feature_count(cfg, 9504, 6336) == 4096
    cfg.reconstruct.max_num_features = 2048
    assert feature_count(cfg, 9504, 6336) == 2048


def test_sift_first_octave_and_global_ba_options():
    from skyplan.config import SkyplanConfig, with_overrides
    from skyplan.errors import ConfigError
    from skyplan.recon.sparse import colmap_options, first_octave

    cfg = SkyplanConfig()
    # auto: the doubled pyramid (-1) only for photos whose longer side at the sparse scale is
    # at most sift_upsample_max_px (1000); max_image_size (1600) caps that side first
    assert first_octave(cfg, 594, 396) == -1 and first_octave(cfg, 1000, 750) == -1
    assert first_octave(cfg, 1188, 792) == 0 and first_octave(cfg, 9504, 6336) == 0
    cfg.reconstruct.max_image_size = 800
    assert first_octave(cfg, 9504, 6336) == -1
    cfg.reconstruct.sift_first_octave = 1
    assert first_octave(cfg, 594, 396) == 1
    assert colmap_options(cfg, 40, (594, 396))["extraction"].sift.first_octave == 1
    o = colmap_options(SkyplanConfig(), 40, (1188, 792))
    assert o["extraction"].sift.first_octave == 0
    assert o["incremental"].mapper.ba_global_ignore_redundant_points3D is True
    off = with_overrides(SkyplanConfig(), {"reconstruct.ba_global_ignore_redundant_points":
                                           False}, "test")
    assert colmap_options(off, 40)["incremental"].mapper.ba_global_ignore_redundant_points3D \
        is False
    for bad in (3, -2, "up"):
        with pytest.raises(ConfigError, match="sift_first_octave"):
            with_overrides(SkyplanConfig(), {"reconstruct.sift_first_octave": bad}, "test")


def _pose(axis) -> PoseRecord:
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    return PoseRecord("a.jpg", 0, "A", 0, T, np.eye(3), 64, 48)


def test_focal_fixed_only_for_parallel_views():
    """A nadir block (all optical axes parallel) keeps its known focal length: bundle adjustment
    cannot tell focal length from depth there; axes 20° either side of the mean refine it."""
    from skyplan.config import SkyplanConfig
    from skyplan.recon.sparse import colmap_options, view_spread_deg
    from skyplan.steps.reconstruct import ImageEntry, _focal_policy

    nadir = [_pose([0, 0, -1])] * 5
    a = np.radians(20.0)
    tilted = [_pose([np.sin(a), 0, -np.cos(a)]), _pose([-np.sin(a), 0, -np.cos(a)])]
    assert view_spread_deg(np.stack([p.world_T_cam for p in nadir])) == pytest.approx(0, abs=1e-6)
    assert view_spread_deg(np.stack([p.world_T_cam for p in tilted])) == pytest.approx(20.0)
    known = [ImageEntry("a.jpg", 64, 48, 60.0, None)]
    unknown = [ImageEntry("a.jpg", 64, 48, None, None)]
    cfg = SkyplanConfig()
    for poses, entries, refined in ((nadir, known, False), (tilted, known, True),
                                    (nadir, unknown, True), ([], known, True)):
        got = _focal_policy(cfg, entries, poses)
        o = colmap_options(cfg, 5, fixed_focal=got["fixed"])
        assert got["refined"] is refined
        assert o["incremental"].ba_refine_focal_length is refined
        assert o["global"].mapper.bundle_adjustment.refine_focal_length is refined
    cfg.reconstruct.fixed_focal_spread_deg = 0.0
    assert _focal_policy(cfg, known, nadir)["refined"] is True


_SIGTERM_PROBE = """
import os, signal, sys, time
signal.signal(signal.SIGTERM, lambda s, f: sys.exit(7))
{load}
os.kill(os.getpid(), signal.SIGTERM)
time.sleep(5)
"""


@pytest.mark.parametrize("load, code", [("from skyplan.recon import load_pycolmap; "
                                          "load_pycolmap()", 7),
                                         ("import pycolmap", -15)])
def test_pycolmap_import_keeps_our_sigterm_handler(load, code):
    """Importing pycolmap installs glog's failure-signal handler (a SIGTERM then aborts with a
    stack trace and no cleanup); `load_pycolmap` puts skyplan's handler back."""
    import subprocess
    import sys

    from tests.util import ROOT

    proc = subprocess.run([sys.executable, "-c", _SIGTERM_PROBE.format(load=load)], cwd=ROOT,
                          capture_output=True, timeout=120)
    assert proc.returncode == code, proc.stderr[-500:]
    assert (b"stack trace" in proc.stderr) is (code != 7)   # glog's handler, not ours
