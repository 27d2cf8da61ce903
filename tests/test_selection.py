"""Compiled selection core: frustum pairs, reconstructability greedy, probes, paper mode."""

from __future__ import annotations

import numpy as np

import tests.voxel_fixtures as vf
from skyplan.config import CameraConfig, SkyplanConfig
from skyplan.formats.voxels import FREE, OCCUPIED, VoxelMap, esdf_from_state
from skyplan.geometry.coverage import photo_overlaps, reconstructability
from skyplan.geometry.selection import reconstruct_greedy
from skyplan.geometry.viewcount import view_counts
from skyplan.geometry.visibility import (
    first_hit,
    observations,
    probe_poses,
    raycasting_scene,
)


def _plane_scene(rng, n_pts=3000, n_views=60):
    cam = CameraConfig()
    pts = np.column_stack([rng.uniform(-15, 15, (n_pts, 2)), np.zeros(n_pts)])
    nrm = np.tile([0.0, 0.0, 1.0], (n_pts, 1))
    pos = np.column_stack([rng.uniform(-12, 12, (n_views, 2)), rng.uniform(5, 9, n_views)])
    yaw = rng.uniform(0, 360, n_views)
    pitch = rng.uniform(-90, -45, n_views)
    return cam, pts, nrm, pos, yaw, pitch


def test_frustum_pairs_match_the_independent_view_count():
    rng = np.random.default_rng(0)
    cam, pts, nrm, pos, yaw, pitch = _plane_scene(rng)
    ground = vf.ground(40.0, z=-0.01)            # a scene that occludes nothing above it
    box = vf.box((-1, -1, 0), (1, 1, 3))         # and one that does
    for mesh in (ground, vf.merge(ground, box)):
        scene = raycasting_scene(*mesh)
        obs = observations(pos, yaw, pitch, cam, pts, nrm, 12.0, 60.0, scene, 1e-3)
        got = np.bincount(obs.sample, minlength=len(pts))
        want = view_counts(pts, nrm, pos, yaw, pitch, cam.fx_px, cam.fy_px, cam.width_px,
                           cam.height_px, 12.0, 60.0, scene, two_sided=False)
        assert got.sum() > 1000
        assert np.array_equal(got, want)


def test_reconstruct_greedy_meets_k_and_reports_the_true_h():
    rng = np.random.default_rng(1)
    cam, pts, nrm, pos, yaw, pitch = _plane_scene(rng, n_pts=800, n_views=120)
    d_max = 12.0
    obs = observations(pos, yaw, pitch, cam, pts, nrm, d_max, 60.0, None, 0.0)
    voff = np.searchsorted(obs.view, np.arange(len(pos) + 1))
    cap = np.bincount(obs.sample, minlength=len(pts))
    dem = np.minimum(cap, 3)
    for prune in (False, True):
        sel, cnt, h = reconstruct_greedy(voff, obs.sample, pos, pts, nrm, d_max, dem,
                                         np.ones(len(pts)), 10.0, 3.0, 0.5, prune=prune)
        assert len(np.unique(sel)) == len(sel)
        chosen = np.isin(obs.view, sel)
        # counts and h recomputed independently (numpy pair enumeration of coverage)
        assert np.array_equal(cnt, np.bincount(obs.sample[chosen], minlength=len(pts)))
        assert np.all(cnt >= dem)
        h_ref = reconstructability(obs.sample[chosen], obs.ray[chosen], obs.range_m[chosen],
                                   obs.cos_inc[chosen], d_max, len(pts))
        assert np.allclose(h, h_ref, atol=1e-9)
        if not prune:
            n_full, h_full = len(sel), h
    # the removal pass keeps every point that reached H at H and takes no h from the others
    assert len(sel) <= n_full
    reached = h_full >= 3.0
    h_all = reconstructability(obs.sample, obs.ray, obs.range_m, obs.cos_inc, d_max, len(pts))
    assert reached.sum() >= 0.8 * (h_all >= 3.0).sum()          # near what the pool allows
    # a higher price per photo: fewer photos, k-cover still met (it is worth λ = 10 a view)
    sel2, cnt2, _ = reconstruct_greedy(voff, obs.sample, pos, pts, nrm, d_max, dem,
                                       np.ones(len(pts)), 10.0, 3.0, 20.0)
    assert len(sel2) < len(sel) and np.all(cnt2 >= np.minimum(dem, 1))
    assert np.all(h[reached] >= 3.0 - 1e-9)


def test_probe_poses_are_valid_and_undersides_have_fewer():
    cfg = SkyplanConfig.model_validate({"planning": {"gsd_m": 0.00086}})
    # a roof slab 4..4.4 m over open ground, in a 0.5 m grid
    vox = 0.5
    shape = (80, 80, 30)
    origin = np.array([-20.0, -20.0, -1.0]) + 0.5 * vox
    state = np.full(shape, FREE, np.uint8)
    z = origin[2] + np.arange(shape[2]) * vox
    xy = origin[0] + np.arange(shape[0]) * vox
    state[:, :, z <= 0] = OCCUPIED
    inx = np.abs(xy) <= 4.5
    state[np.ix_(inx, inx, (z >= 4.0) & (z <= 4.5))] = OCCUPIED
    vm = VoxelMap(state, esdf_from_state(state, vox), origin, vox)
    mesh = vf.merge(vf.box((-4.5, -4.5, 4.0), (4.5, 4.5, 4.4)), vf.ground(20.0))
    scene = raycasting_scene(*mesh)
    pts = np.array([[3.5, 0.0, 4.4], [3.5, 0.0, 4.0], [10.0, 0.0, 0.0]])
    nrm = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0]])
    pi, c, ray = probe_poses(pts, nrm, vm, scene, cfg)
    n = np.bincount(pi, minlength=3)
    assert n[1] < n[0] and n[1] < n[2] and n[0] > 0
    dr = cfg.drone
    assert np.all((c[:, 2] >= dr.min_altitude_m) & (vm.state_at(c) == FREE))
    assert np.all(vm.clearance(c) >= dr.safety_distance_m + 0.5 * vm.voxel_size)
    rng_ = np.linalg.norm(pts[pi] - c, axis=1)
    assert np.all(first_hit(scene, c, ray) >= rng_ - 1e-2)          # unoccluded
    cos_inc = -np.einsum("nc,nc->n", ray, nrm[pi])
    assert np.all(cos_inc >= np.cos(np.radians(cfg.planning.incidence_max_deg)) - 1e-6)


def test_photo_overlaps_of_a_nadir_grid():
    cam = CameraConfig()
    w, h = cam.footprint_m(10.0)
    # a nadir grid, heading 0 (image y = north): rows 0.4 h apart (60 % front), columns
    # 0.7 w apart (30 % side)
    xs, ys = np.meshgrid(np.arange(-2, 3) * 0.7 * w, np.arange(-2, 3) * 0.4 * h)
    pos = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 10.0)])
    g = np.stack(np.meshgrid(np.linspace(-25, 25, 400), np.linspace(-25, 25, 400)), -1)
    pts = np.column_stack([g.reshape(-1, 2), np.zeros(160000)])
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    yaw, pitch = np.zeros(len(pos)), np.full(len(pos), -90.0)
    obs = observations(pos, yaw, pitch, cam, pts, nrm, 30.0, 60.0, None, 0.0)
    from skyplan.geometry.visibility import camera_rotations

    front, side = photo_overlaps(obs.view, obs.sample, pos, camera_rotations(yaw, pitch))
    centre = 12
    assert abs(front[centre] - 0.6) < 0.02 and abs(side[centre] - 0.3) < 0.02


def test_paper_mode_and_reconstruct_on_a_box(tmp_path):
    from skyplan.geometry.angles import direction_from_angles
    from skyplan.geometry.coverage import coverage_on_mesh
    from skyplan.steps import viewpoints as vp
    from tests.test_viewpoints import coarse_cfg, make_ws

    cfg = coarse_cfg()
    ws, mesh = make_ws(tmp_path, [vf.box((-3, -3, 0), (3, 3, 4))], cfg, ground_half=12.0)
    paper = vp.run(ws, coarse_cfg(viewpoints={"selection": "paper"}))
    st = paper.stats
    # one pose per sample that has a feasible one, no repair, no pool extras, no selection
    assert st["repaired"] == 0 and st["pool"] == st["selected"] == st["primary_feasible"]
    d = vp.standoff(cfg)["distance_m"]
    for v in paper.viewpoints.viewpoints:
        ray = np.asarray(v.target) - np.asarray(v.position)
        assert abs(np.linalg.norm(ray) - d) < 1e-6                 # at the stand-off
        axis = direction_from_angles(np.array([v.yaw_deg]), np.array([v.pitch_deg]))[0]
        assert ray @ axis / d > 1 - 1e-6                           # target on the axis
    rec = vp.run(ws, cfg)
    mc = vp.run(ws, coarse_cfg(viewpoints={"selection": "multicover"}))
    cov = {name: coverage_on_mesh(*mesh, None, None, r.viewpoints, cfg, n_samples=3000)
           for name, r in (("rec", rec), ("mc", mc))}
    # reconstructability is what the default optimises: it must beat the bare k-cover on
    # the ground truth (h >= 3 area), and keep its k-cover
    assert cov["rec"]["frac_h_ge3"] > cov["mc"]["frac_h_ge3"] + 0.2
    assert cov["rec"]["frac_ge3"] >= cov["mc"]["frac_ge3"] - 0.02


def test_removal_tolerance_keeps_targets_and_bounds_the_loss():
    rng = np.random.default_rng(2)
    cam, pts, nrm, pos, yaw, pitch = _plane_scene(rng, n_pts=800, n_views=150)
    d_max, H, tol = 12.0, 3.0, 1.0
    obs = observations(pos, yaw, pitch, cam, pts, nrm, d_max, 60.0, None, 0.0)
    voff = np.searchsorted(obs.view, np.arange(len(pos) + 1))
    dem = np.minimum(np.bincount(obs.sample, minlength=len(pts)), 3)
    args = (voff, obs.sample, pos, pts, nrm, d_max, dem, np.ones(len(pts)), 10.0, H, 0.5)
    full, _, h_full = reconstruct_greedy(*args, prune=False)
    strict, _, _ = reconstruct_greedy(*args)
    info: dict = {}
    sel, cnt, h = reconstruct_greedy(*args, removal_tolerance=tol, info=info)
    assert info["greedy_picks"] == len(full) and info["removed_views"] == len(full) - len(sel)
    assert set(sel) <= set(full) and len(sel) < len(strict) <= len(full)
    chosen = np.isin(obs.view, sel)
    h_ref = reconstructability(obs.sample[chosen], obs.ray[chosen], obs.range_m[chosen],
                               obs.cos_inc[chosen], d_max, len(pts))
    assert np.allclose(h, h_ref, atol=1e-5)     # (the observations' rays: ~1e-7 apart)
    assert np.array_equal(cnt, np.bincount(obs.sample[chosen], minlength=len(pts)))
    assert np.all(cnt >= dem)                                   # every k-cover kept
    met = h_full >= H
    assert np.all(h[met] >= H - 1e-9)                           # every point at H stays
    # the points below H lose at most tol of h per removed view, in total
    assert (h_full[~met] - h[~met]).sum() <= tol * info["removed_views"] + 1e-9


def test_farther_pool_candidates_stay_within_the_gsd_range():
    from skyplan.steps import viewpoints as vp
    from tests.test_viewpoints import coarse_cfg

    vox = 0.5
    shape = (80, 80, 40)
    origin = np.array([-20.0, -20.0, -1.0]) + 0.5 * vox
    state = np.full(shape, FREE, np.uint8)
    state[:, :, origin[2] + np.arange(shape[2]) * vox <= 0] = OCCUPIED
    vm = VoxelMap(state, esdf_from_state(state, vox), origin, vox)
    scene = raycasting_scene(*vf.ground(20.0))
    cfg = coarse_cfg(viewpoints={"pool_cone_views": 0, "pool_normal_views": 0,
                                 "pool_distance_factors": [0.7, 1.25, 2.0]})
    geo = vp.standoff(cfg)
    P = np.array([[0.0, 0.0, 0.0], [3.0, -2.0, 0.0], [-4.0, 5.0, 0.0]])
    Pn = np.tile([0.0, 0.0, 1.0], (3, 1))
    rays = np.tile([0.0, 0.0, -1.0], (3, 1))
    cams = P - geo["distance_m"] * rays
    c, d, s, n_base = vp.candidate_pool(P, Pn, cams, rays, rays, np.ones(3, bool), cfg, vm,
                                        scene, 0.1)
    assert n_base == 3
    r = np.linalg.norm(P[s] - c, axis=1)[n_base:] / geo["distance_m"]
    # 0.7 and 1.25 of the stand-off for each sample; 2.0 is past the GSD range limit
    assert geo["range_limit_m"] < 2.0 * geo["distance_m"]
    assert np.allclose(np.sort(r), [0.7] * 3 + [1.25] * 3)
    assert np.all(r * geo["distance_m"] <= geo["range_limit_m"] + 1e-9)
