"""`skyplan evaluate` on synthetic clouds with a known transform, noise and outliers."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest

from skyplan.config import SkyplanConfig
from skyplan.geometry.accuracy import fscore
from skyplan.geometry.registration import voxel_filter
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.steps import evaluate
from skyplan.workspace import Workspace, write_json
from tests.photo_scene import install_test_scene, scene_mesh
from tests.util import run_cli

SIGMA = 0.01


def _rot(axis, deg) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return o3d.geometry.get_rotation_matrix_from_axis_angle(axis * np.radians(deg))


def _workspace(tmp_path, M: np.ndarray, georegistered: bool, outlier_frac: float = 0.0,
               drop_label: int | None = None, seed: int = 5) -> tuple[Workspace, np.ndarray]:
    """GT test scene + a 'reconstruction': noisy GT samples moved by the 4x4 ``M``."""
    ws = Workspace(tmp_path / "ws")
    ws.root.mkdir()
    ws.save_config(SkyplanConfig())
    install_test_scene(ws)
    v, t, lab = scene_mesh()
    rng = np.random.default_rng(seed)
    pts, tri, n, _ = sample_mesh_area(v, t, 60000, seed)
    if drop_label is not None:
        keep = lab[tri] != drop_label
        pts, tri, n = pts[keep], tri[keep], n[keep]
    pts = pts + n * rng.normal(0, SIGMA, len(pts))[:, None]  # error along the normal
    n_out = int(round(outlier_frac * len(pts)))
    if n_out:
        pts[:n_out] += np.array([0, 0, 1.0])  # 1 m above the surface: far beyond tau
    moved = pts @ M[:3, :3].T + M[:3, 3]
    ws.sfm_dir.mkdir()
    o3d.io.write_point_cloud(str(ws.sfm_points),
                             o3d.geometry.PointCloud(o3d.utility.Vector3dVector(moved)))
    write_json(ws.sfm_report, {"georegistered": georegistered, "registered_images": 30,
                               "captured_images": 32, "mean_reprojection_error_px": 0.61})
    return ws, pts


def _transform(R, t) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def _check_recovered(T_found, M, rot_deg=0.3, trans_m=0.02):
    E = np.asarray(T_found) @ M  # should be identity
    s = np.cbrt(np.linalg.det(E[:3, :3]))
    R = E[:3, :3] / s
    ang = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert abs(s - 1) < 0.005 and ang < rot_deg
    # residual displacement over the scene's extent
    corners = np.array([[x, y, z] for x in (-6, 6) for y in (-6, 6) for z in (0, 2)])
    assert np.abs(corners @ E[:3, :3].T + E[:3, 3] - corners).max() < trans_m


def test_sampling_and_voxel_filter():
    v, t, lab = scene_mesh()
    pts, tri, _, _ = sample_mesh_area(v, t, 200000, 0)
    area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    # area-weighted: each region's share of samples equals its share of area
    for k in range(3):
        assert np.isclose((lab[tri] == k).mean(), area[lab == k].sum() / area.sum(), atol=0.01)
    keep = voxel_filter(pts, 0.1)
    keys = np.floor(pts[keep] / 0.1).astype(int)
    assert len(np.unique(keys, axis=0)) == len(keep)  # exactly one point per voxel
    assert len(np.unique(np.floor(pts / 0.1).astype(int), axis=0)) == len(keep)
    assert fscore(0.5, 1.0) == pytest.approx(2 / 3)


def test_icp_recovers_small_offset_and_error_distribution(tmp_path):
    M = _transform(_rot([0.3, 0.2, 1.0], 1.0), [0.05, -0.04, 0.03])
    ws, pts = _workspace(tmp_path, M, georegistered=True, outlier_frac=0.05)
    cfg = ws.load_config()
    cfg.evaluate.icp_max_distance_m = 0.4
    # a voxel below the point spacing keeps (almost) every point: the reported distribution
    # is then that of all the points we made
    cfg.evaluate.voxel_m = 0.03
    cfg.evaluate.gt_samples_per_voxel = 1.0
    rep = evaluate.run(ws, cfg).report
    assert rep["registration"]["coarse"].startswith("none")
    _check_recovered(rep["registration"]["transform"], M)
    # known error distribution: the true distances of the points before they were moved
    v, t, _ = scene_mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                        o3d.core.Tensor(t.astype(np.uint32)))
    d_true = scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    inl = d_true < 0.1
    assert np.median(d_true[inl]) == pytest.approx(0.6745 * SIGMA, rel=0.1)  # |N(0, sigma)|
    pm = rep["point_to_mesh"]
    assert pm["median_m"] == pytest.approx(np.median(d_true), rel=0.1)
    assert pm["p90_m"] == pytest.approx(np.percentile(d_true, 90), rel=0.15)
    # 5 % outliers 1 m off: accuracy at tau = 0.1 m is 0.95
    assert rep["accuracy"] == pytest.approx(0.95, abs=0.015)
    assert rep["completeness"] > 0.97
    assert rep["fscore"] == pytest.approx(fscore(rep["accuracy"], rep["completeness"]))
    assert rep["error_p90_m"] < rep["tau_m"] < rep["error"]["p99_m"]
    assert rep["registered_images"] == 30 and rep["mean_reprojection_error_px"] == 0.61
    h = rep["histogram"]
    assert len(h["bin_edges_m"]) == len(h["counts"]) + 1
    assert sum(h["counts"]) == rep["points"]["recon_voxel"]
    assert h["counts"][-1] >= 0.8 * 0.05 * rep["points"]["recon_voxel"]  # outliers: last bin
    cloud = o3d.io.read_point_cloud(str(ws.eval_error_cloud))
    assert len(cloud.points) == rep["points"]["recon_voxel"] and cloud.has_colors()


@pytest.mark.parametrize("claims_geo", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_fpfh_ransac_recovers_large_offset_when_not_georegistered(tmp_path, claims_geo):
    """Not geo-registered (or claimed so but not overlapping the GT): FPFH + RANSAC + ICP."""
    M = _transform(_rot([0.1, -0.2, 1.0], 35.0), [3.0, -2.0, 1.0])
    ws, _ = _workspace(tmp_path, M, georegistered=claims_geo)
    rep = evaluate.run(ws, ws.load_config()).report
    assert rep["registration"]["coarse"].startswith("FPFH")
    assert ("geo_overlap_fitness" in rep["registration"]) == claims_geo
    _check_recovered(rep["registration"]["transform"], M, rot_deg=0.5, trans_m=0.04)
    assert rep["accuracy"] > 0.98 and rep["completeness"] > 0.97


def test_per_region_completeness_and_cli(tmp_path):
    ws, _ = _workspace(tmp_path, np.eye(4), georegistered=True, drop_label=0)  # no ground
    write_json(ws.coverage_report, {"surfaces": {"gt": {
        "frac_ge1": 0.9, "frac_ge3": 0.8, "frac_h_ge3": 0.7,
        "per_region": {"facade": {"frac_ge1": 0.95, "frac_ge3": 0.85}}}}})
    proc = run_cli("evaluate", ws.root)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(ws.eval_report.read_text())
    pr = rep["per_region"]
    assert pr["ground"]["completeness"] < 0.1
    assert pr["facade"]["completeness"] > 0.95 and pr["roof"]["completeness"] > 0.95
    assert pr["facade"]["error_median_m"] < rep["tau_m"]
    # the structure score leaves the ground out: a model without ground is complete there
    st = rep["structure"]
    assert "ground" not in st["regions"] and "facade" in st["regions"]
    assert st["completeness"] > 0.95 and st["fscore"] > 0.95 > rep["fscore"]
    others = [r for r in pr if r != "ground"]
    assert st["gt_points"] == sum(pr[r]["gt_points"] for r in others)
    assert st["completeness"] == pytest.approx(sum(
        pr[r]["gt_points"] * pr[r]["completeness"] for r in others) / st["gt_points"])
    # the predicted coverage sits beside the measured completeness
    assert pr["facade"]["predicted_frac_ge3"] == 0.85 and "predicted_frac_ge3" not in pr["roof"]
    assert rep["predicted_coverage"] == {"frac_ge1": 0.9, "frac_ge3": 0.8, "frac_h_ge3": 0.7}
    assert ws.eval_histogram.exists()
    # missing ground truth: one line, non-zero exit, no eval output
    ws.gt_mesh.unlink()
    import shutil

    shutil.rmtree(ws.eval_dir)
    proc = run_cli("evaluate", ws.root)
    assert proc.returncode != 0 and "ground truth" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not ws.eval_dir.exists()
