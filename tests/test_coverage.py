"""`skyplan coverage`, bad input of `skyplan viewpoints`, and coverage on the built-in scenes."""

from __future__ import annotations

import json
import math

import numpy as np
import open3d as o3d
import pytest

import tests.voxel_fixtures as vf
from skyplan.config import CameraConfig, SkyplanConfig
from skyplan.formats.viewpoints import Viewpoint, ViewpointSet, read_viewpoints
from skyplan.geometry import coverage as cov
from skyplan.geometry.angles import angles_from_direction
from skyplan.manifest import write_manifest
from skyplan.steps import viewpoints as vp
from skyplan.workspace import Workspace
from tests.test_viewpoints import coarse_cfg, make_ws
from tests.util import run_cli


def _plane(half=20.0):
    v = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _nadir(x, y, z, vid=0):
    return Viewpoint(id=vid, position=(x, y, z), yaw_deg=0.0, pitch_deg=-90.0,
                     target=(x, y, 0.0), distance_m=z, gsd_m=0.0)


def test_coverage_single_nadir_view_matches_footprint():
    cfg = SkyplanConfig.model_validate({"planning": {"gsd_m": 0.001}})
    cam = cfg.camera
    d = cam.distance_for_gsd(0.001)
    vs = ViewpointSet(camera=cam, viewpoints=[_nadir(0, 0, d)])
    v, t = _plane()
    s = cov.coverage_on_mesh(v, t, None, None, vs, cfg, n_samples=40000)
    fw, fh = cam.footprint_m(d)
    assert s["area_m2"] == pytest.approx(1600.0, rel=1e-6)
    # nadir at the target distance: the whole footprint is within incidence and GSD limits
    assert s["frac_ge1"] == pytest.approx(fw * fh / 1600.0, rel=0.05)
    assert s["frac_ge3"] == 0.0 and s["frac_h_ge3"] == 0.0
    # a view at 1.6 x the GSD distance is beyond gsd_max_factor = 1.5: counts for nothing
    far = ViewpointSet(camera=cam, viewpoints=[_nadir(0, 0, 1.6 * d)])
    assert cov.coverage_on_mesh(v, t, None, None, far, cfg, n_samples=5000)["frac_ge1"] == 0.0


def test_reconstructability_matches_formula_for_two_views():
    cfg = SkyplanConfig.model_validate({"planning": {"gsd_m": 0.001}})
    cam = cfg.camera
    d = cam.distance_for_gsd(0.001)
    ang = math.radians(20.0)
    vps = []
    for i, sgn in enumerate((-1, 1)):
        pos = np.array([sgn * d * math.sin(ang / 2), 0.0, d * math.cos(ang / 2)])
        h, p = angles_from_direction(-pos)
        vps.append(Viewpoint(id=i, position=tuple(pos), yaw_deg=float(h), pitch_deg=float(p),
                             target=(0.0, 0.0, 0.0), distance_m=d, gsd_m=0.0))
    vs = ViewpointSet(camera=cam, viewpoints=vps)
    v, t = _plane(0.05)                                             # a tiny patch at the origin
    s = cov.coverage_on_mesh(v, t, None, None, vs, cfg, n_samples=50, return_samples=True)
    dmax = s["d_max_m"]
    sig = lambda x, x0, k: 1 / (1 + math.exp(-k * (x - x0)))       # noqa: E731
    q = (sig(ang, math.pi / 16, 32) * (1 - d / dmax) * (1 - sig(ang, math.pi / 4, 8))
         * math.cos(ang / 2))
    assert np.allclose(s["_samples"]["h"], q, rtol=5e-3)
    assert s["frac_ge1"] == 1.0 and np.all(s["_samples"]["count"] == 2)


def test_reconstructability_sums_every_view_pair_of_each_sample():
    rng = np.random.default_rng(7)
    n, m = 40, 600                                   # 40 samples, 600 observations
    sample = rng.integers(0, n, m)
    sample[sample == 5] = 6                          # a sample with no observation
    sample[np.flatnonzero(sample == 9)[1:]] = 10     # ... and one with a single one
    ray = rng.normal(size=(m, 3))
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    dist, cos_t, d_max = rng.uniform(5, 40, m), rng.uniform(0.1, 1, m), 45.0
    sig = lambda x, x0, k: 1 / (1 + math.exp(-k * (x - x0)))       # noqa: E731
    want = np.zeros(n)
    for i in range(m):                               # the formula, pair by pair
        for j in range(i + 1, m):
            if sample[i] == sample[j]:
                a = math.acos(min(1.0, max(-1.0, float(ray[i] @ ray[j]))))
                want[sample[i]] += (sig(a, math.pi / 16, 32) * (1 - sig(a, math.pi / 4, 8))
                                    * (1 - max(dist[i], dist[j]) / d_max)
                                    * min(cos_t[i], cos_t[j]))
    got = cov.reconstructability(sample, ray, dist, cos_t, d_max, n)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
    assert got[5] == 0.0 and got[9] == 0.0 and np.count_nonzero(got) == n - 2
    # partial sums of a few pairs at a time (the order of the sums) change nothing but ulps
    small = cov._h_sums(*_groups(sample, ray, dist, cos_t), d_max, 7)
    assert np.allclose(small, got[np.unique(sample)], rtol=1e-12)


def _groups(sample, ray, dist, cos_t):
    o = np.argsort(sample, kind="stable")
    s = sample[o]
    starts = np.r_[np.flatnonzero(np.r_[True, s[1:] != s[:-1]]), len(s)].astype(np.int64)
    return starts, ray[o], dist[o], cos_t[o]


def test_coverage_occlusion_by_the_mesh():
    cfg = SkyplanConfig.model_validate({"planning": {"gsd_m": 0.001}})
    d = cfg.camera.distance_for_gsd(0.001)
    roof = vf.box((-30, -30, 3.0), (30, 30, 3.2))                   # a big slab above the plane
    v, t = vf.merge(_plane(), roof)
    vs = ViewpointSet(camera=cfg.camera, viewpoints=[_nadir(0, 0, d)])
    s = cov.coverage_on_mesh(v, t, np.r_[np.zeros(2, int), np.ones(len(roof[1]), int)],
                             ["ground", "roof"], vs, cfg, n_samples=20000)
    assert s["per_region"]["ground"]["frac_ge1"] == 0.0
    assert s["per_region"]["roof"]["frac_ge1"] > 0.0


def test_coverage_cli_writes_report_and_heatmaps(tmp_path):
    cfg = coarse_cfg()
    ws, mesh = make_ws(tmp_path, [vf.box((-3, -3, 0), (3, 3, 4))], cfg, ground_half=12.0)
    labels = np.zeros(len(mesh[1]), np.int32)
    labels[:12] = 1
    vf.write_gt(ws, mesh, labels, ["ground", "building"])
    p = run_cli("coverage", ws.root)                                 # no viewpoints yet
    assert p.returncode != 0 and p.stderr.strip().startswith("error:")
    assert "\n" not in p.stderr.strip() and not ws.coverage_dir.exists()
    assert run_cli("viewpoints", ws.root).returncode == 0
    p = run_cli("coverage", ws.root)
    assert p.returncode == 0, p.stderr
    rep = json.loads((ws.coverage_report).read_text())
    for name in ("fused", "gt"):
        s = rep["surfaces"][name]
        for key in ("area_m2", "n_samples", "frac_ge1", "frac_ge3", "frac_h_ge3", "gsd_hist",
                    "incidence_hist"):
            assert key in s
        assert (ws.coverage_heatmap(name)).stat().st_size > 1000
    assert set(rep["surfaces"]["gt"]["per_region"]) == {"ground", "building"}
    assert rep["surfaces"]["gt"]["frac_ge3"] > 0.8
    # a single box seen all round: one view-graph component holding every view
    g = rep["surfaces"]["gt"]["view_graph"]
    assert g["views"] == rep["viewpoints"] and sum(g["component_sizes"]) == g["views"]
    assert g["components"] == 1 and g["links"] >= g["views"] - 1
    assert "view graph: 1 component(s)" in p.stdout + p.stderr


# --- bad input -----------------------------------------------------------------------------
def _assert_refused(ws, *args, code=None, words=()):
    p = run_cli("viewpoints", ws.root, *args)
    assert p.returncode != 0
    if code is not None:
        assert p.returncode == code
    line = p.stderr.strip()
    assert line.startswith("error:") and "\n" not in line, p.stderr
    for w in words:
        assert w in line
    assert not ws.viewpoints.exists() and not ws.viewpoints_csv.exists()


def test_bad_voxels_refused_without_partial_output(tmp_path):
    cfg = coarse_cfg()
    ws = Workspace(tmp_path / "empty")
    ws.root.mkdir()
    ws.save_config(cfg)
    _assert_refused(ws, words=("missing",))                          # no voxels at all
    ws, _ = make_ws(tmp_path, [vf.box((-2, -2, 0), (2, 2, 3))], cfg, ground_half=8.0)
    # stale: surface.ply changed after fuse wrote its manifest
    good = ws.surface.read_bytes()
    pcd = o3d.io.read_point_cloud(str(ws.surface))
    o3d.io.write_point_cloud(str(ws.surface), pcd.voxel_down_sample(0.5))
    _assert_refused(ws, words=("stale",))
    # empty surface (manifest consistent)
    ws.surface.write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                          "property float y\nproperty float z\nend_header\n")
    write_manifest(ws, "fuse", cfg, ("planning",), [], [ws.surface, ws.voxel_mesh, ws.occupancy],
                      0.0)
    _assert_refused(ws, words=("empty",))
    ws.surface.write_bytes(good)
    write_manifest(ws, "fuse", cfg, ("planning",), [], [ws.surface, ws.voxel_mesh, ws.occupancy],
                      0.0)
    assert vp.run(ws, cfg).viewpoints.viewpoints                     # restored: it plans


def test_bad_settings_refused_without_partial_output(tmp_path):
    cfg = coarse_cfg()
    ws, _ = make_ws(tmp_path, [vf.box((-2, -2, 0), (2, 2, 3))], cfg, ground_half=8.0)
    # a GSD no feasible distance reaches: 0.1 mm needs 0.93 m < safety distance 1.5 m
    ws.save_config(coarse_cfg(planning={"gsd_m": 0.0001}))
    _assert_refused(ws, code=3, words=("safety distance",))
    # overlap >= 100 % or <= 0, zero/negative camera sizes: the config refuses
    import yaml

    from skyplan.config import load_config
    from skyplan.errors import ConfigError

    bad = [("planning", "overlap_front", 1.0), ("camera", "focal_mm", 0.0),
           ("planning", "overlap_side", 0.0), ("planning", "overlap_front", 1.5),
           ("camera", "sensor_width_mm", -1.0), ("camera", "sensor_height_mm", 0.0),
           ("camera", "width_px", 0), ("camera", "height_px", -5)]
    for n, (sec, key, val) in enumerate(bad):
        data = coarse_cfg().model_dump(mode="json")
        data[sec][key] = val
        ws.config_path.write_text(yaml.safe_dump(data))
        if n < 2:
            _assert_refused(ws, words=(key,))                       # through the CLI
        else:
            with pytest.raises(ConfigError, match=key):
                load_config(ws.config_path)
    ws.save_config(cfg)
    assert vp.run(ws, cfg).viewpoints.viewpoints
    assert read_viewpoints(ws.viewpoints).viewpoints


# --- built-in scenes -----------------------------------------------------------------------
def fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


def coverable(points, normals, mesh, cfg, ranges) -> np.ndarray:
    """Independent: a camera at one of ``ranges`` along some direction within the incidence
    limit and the gimbal range is in free space (outside the solid, ≥ safety distance from the
    mesh, within altitude limits) and sees the point unoccluded."""
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(mesh[0].astype(np.float32)),
                     o3d.core.Tensor(np.asarray(mesh[1]).astype(np.uint32)))
    dirs = fibonacci_sphere(400)
    dr, pl = cfg.drone, cfg.planning
    # camera looks along -dir: its pitch is asin(-dir_z)
    pitch = np.degrees(np.arcsin(-dirs[:, 2]))
    dirs = dirs[(pitch >= dr.gimbal_pitch_min_deg) & (pitch <= dr.gimbal_pitch_max_deg)]
    ok = np.zeros(len(points), bool)
    cmax = math.cos(math.radians(pl.incidence_max_deg))
    for dvec in dirs:
        face = normals @ dvec >= cmax
        for rho in ranges:
            i = np.flatnonzero(face & ~ok)
            if len(i) == 0:
                continue
            cam = (points[i] + rho * dvec).astype(np.float32)
            dist = sc.compute_distance(o3d.core.Tensor(cam)).numpy()
            good = ((dist >= dr.safety_distance_m) & (cam[:, 2] >= dr.min_altitude_m)
                    & (cam[:, 2] <= dr.max_altitude_m))
            rays = np.concatenate([points[i] + 1e-3 * dvec, np.tile(dvec, (len(i), 1))], 1)
            hit = sc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
            good &= hit >= rho
            ok[i[good]] = True
    return ok


SCENES = {"pavilion": {"gsd_m": 0.00086}, "sculpture": {"gsd_m": 0.00064},
          "complex": {"gsd_m": 0.0013}}


@pytest.mark.parametrize("name", ["pavilion", pytest.param("sculpture", marks=pytest.mark.slow),
                                  pytest.param("complex", marks=pytest.mark.slow)])
def test_builtin_scene_coverage(tmp_path, name):
    pytest.importorskip("skyplan.scenes")
    cfg = coarse_cfg(planning=SCENES[name])
    ws = Workspace(tmp_path / name)
    ws.root.mkdir()
    ws.save_config(cfg)
    mesh = vf.write_scene_voxels(ws, name, cfg)
    res = vp.run(ws, cfg)
    vs = res.viewpoints
    from skyplan.scenes import get_scene

    sc = get_scene(name)
    s = cov.coverage_on_mesh(mesh[0], mesh[1], sc.labels, sc.label_names, vs, cfg,
                             n_samples=3000, return_samples=True)
    smp = s["_samples"]
    d = vp.standoff(cfg)["distance_m"]
    can = coverable(smp["points"], smp["normals"], mesh, cfg, ranges=(0.5 * d, d))
    w = smp["weight"]
    frac = w[can & (smp["count"] >= cfg.planning.min_views)].sum() / w[can].sum()
    assert can.mean() > 0.8
    assert frac >= 0.95, f"{name}: {frac:.3f} of the coverable GT surface has >= 3 views"
    # safety against the ground-truth mesh, GSD within the limit
    scn = o3d.t.geometry.RaycastingScene()
    scn.add_triangles(o3d.core.Tensor(mesh[0].astype(np.float32)),
                      o3d.core.Tensor(mesh[1].astype(np.uint32)))
    pos = o3d.core.Tensor(vs.positions.astype(np.float32))
    assert scn.compute_distance(pos).numpy().min() >= cfg.drone.safety_distance_m - 1e-3
    assert not scn.compute_occupancy(pos).numpy().any()
    lim = cfg.planning.gsd_max_factor * cfg.planning.gsd_m
    assert max(v.gsd_m for v in vs.viewpoints) <= lim
    edges = s["gsd_hist"]["bin_edges_m"]
    counts = s["gsd_hist"]["counts"]
    over = sum(c for c, lo in zip(counts, edges[:-1], strict=True) if lo >= lim - 1e-12)
    seen = smp["count"] >= 1
    assert np.all(smp["best_gsd"][seen] <= lim * (1 + 1e-9))
    assert over <= 0.05 * sum(counts)
    assert isinstance(vs.camera, CameraConfig)


def test_heatmap_splat_keeps_the_point_nearest_the_viewer():
    from skyplan.steps.coverage import splat

    # two layers over the same 4 x 2 m patch: the upper one (depth 1) hides the lower one
    u, v = np.meshgrid(np.arange(0.25, 4, 0.5), np.arange(0.25, 2, 0.5))
    u, v = np.tile(u.ravel(), 2), np.tile(v.ravel(), 2)
    depth = np.repeat([0.0, 1.0], len(u) // 2)
    value = np.repeat([1.0, 5.0], len(u) // 2)
    img, ext = splat(u, v, depth, value, px=8)
    assert img.shape == (4, 8) and np.all(img == 5.0)
    assert ext[0] == 0.25 and ext[1] == pytest.approx(0.25 + 8 * 3.5 / 8)
    img, _ = splat(u, v, -depth, value, px=8)                # seen from the other side
    assert np.all(img == 1.0)
    img, _ = splat(np.array([0.0, 10.0]), np.array([0.0, 0.0]), np.zeros(2),
                   np.array([2.0, 3.0]), px=10)              # empty pixels stay NaN
    assert img[0, 0] == 2.0 and img[0, -1] == 3.0 and np.isnan(img[0, 1:-1]).all()
