"""`skyplan viewpoints`: sampling, tangent-circle and normal directions, feasibility, selection."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import tests.voxel_fixtures as vf
from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.viewpoints import read_viewpoints
from skyplan.geometry.angles import angles_from_direction, camera_rotation
from skyplan.geometry.sampling import even_subsample, sample_mesh_area
from skyplan.geometry.tangent import (
    AMBIGUOUS,
    AREA,
    CIRCUMSCRIBED,
    FEW,
    INSCRIBED,
    STRAIGHT,
    tangent_directions,
    tangent_directions_2d,
)
from skyplan.geometry.visibility import camera_rotations, raycasting_scene
from skyplan.manifest import read_manifest
from skyplan.steps import viewpoints as vp
from skyplan.workspace import Workspace

# coarse settings: d = 8 m, spacing 2.2 m -> hundreds of samples on a pavilion-sized scene
COARSE = {"planning": {"gsd_m": 0.00086, "voxel_size_m": 0.2, "overlap_front": 0.6,
                       "overlap_side": 0.6, "occupancy_voxel_m": 0.5},
          # perfect voxels have exact normals: no margin for the fused normals' error
          "viewpoints": {"coverage_samples": 4000, "incidence_margin_deg": 0.0}}


def coarse_cfg(**over) -> SkyplanConfig:
    data = {k: dict(v) for k, v in COARSE.items()}
    for sec, vals in over.items():
        data.setdefault(sec, {}).update(vals)
    return SkyplanConfig.model_validate(data)


PAVILION = [vf.box((-3, -3, 0), (3, 3, 4)), vf.box((-4.5, -4.5, 4), (4.5, 4.5, 4.4))]


def make_ws(tmp_path, solids, cfg, ground_half=21.0, name="ws"):
    ws = Workspace(tmp_path / name)
    ws.root.mkdir(parents=True)
    ws.save_config(cfg)
    mesh = vf.write_perfect_voxels(ws, solids, ground_half=ground_half, cfg=cfg)
    return ws, mesh


@pytest.fixture(scope="module")
def pavilion(tmp_path_factory):
    """One perfect-knowledge pavilion, planned with both methods (raw base poses + selected)."""
    tmp = tmp_path_factory.mktemp("pav")
    cfg = coarse_cfg()
    ws, mesh = make_ws(tmp, PAVILION, cfg)
    out = {"ws": ws, "mesh": mesh, "cfg": cfg}
    for method in ("tangent", "normal"):
        raw = coarse_cfg(planning={"method": method},
                         viewpoints={"selection": "none", "pool_cone_views": 0})
        out[("raw", method)] = vp.run(ws, raw).viewpoints
        out[("sel", method)] = vp.run(ws, coarse_cfg(planning={"method": method})).viewpoints
    return out


# --- sampling ------------------------------------------------------------------------------
@pytest.mark.parametrize("tilt", [0.0, 37.0, 90.0])
def test_sample_spacing_matches_overlap_on_a_plane(tilt):
    cfg = coarse_cfg()
    cam, pl = cfg.camera, cfg.planning
    geo = vp.standoff(cfg)
    d = cam.distance_for_gsd(pl.gsd_m)
    fw, fh = d * cam.sensor_width_mm / cam.focal_mm, d * cam.sensor_height_mm / cam.focal_mm
    want = min(fw * (1 - pl.overlap_side), fh * (1 - pl.overlap_front))
    assert geo["spacing_m"] == pytest.approx(want, rel=1e-9)
    # a 40 m x 40 m plane tilted about x, dense random points (5 cm)
    rng = np.random.default_rng(3)
    uv = rng.random((640_000, 2)) * 40.0
    a = math.radians(tilt)
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, math.cos(a), math.sin(a)])
    pts = uv[:, :1] * e1 + uv[:, 1:] * e2
    idx = even_subsample(pts, want, seed=1)
    inner = np.all((uv[idx] > 8) & (uv[idx] < 32), axis=1)
    spacing = math.sqrt(24.0 * 24.0 / inner.sum())
    assert spacing == pytest.approx(want, rel=0.10)
    nn = cKDTree(pts[idx]).query(pts[idx], k=2)[0][:, 1]
    assert nn.min() > 0.6 * want                                  # no clumps
    gap = cKDTree(pts[idx]).query(pts)[0]
    assert gap.max() < 1.0 * want                                 # no gaps


# --- tangent circle: analytic sections -----------------------------------------------------
def test_degenerate_sections():
    r = 1.0
    t = np.linspace(-0.9, 0.9, 12)
    line = np.stack([t, np.zeros_like(t)], 1)                     # straight section y = 0
    blob = np.random.default_rng(0).random((12, 2)) - 0.5         # an area, not a curve
    T = np.stack([line, line, line[:3].repeat(4, 0), blob])
    T[:, 0] = [0.0, 0.0]
    valid = np.ones((4, 12), bool)
    valid[2, 3:] = False                                          # too few neighbours
    P = np.zeros((4, 2))
    A = np.array([[0.0, -5.0], [3.0, 0.0], [0.0, -5.0], [0.0, -5.0]])
    u, case, _ = tangent_directions_2d(P, T, valid, A, r, 6, 5, 2.0, 25.0)
    assert case.tolist() == [STRAIGHT, AMBIGUOUS, FEW, AREA]
    assert np.allclose(u[0], [0.0, -1.0])        # looks towards the centroid side of the line
    assert np.allclose(u[2], 0.0) and np.allclose(u[3], 0.0)


def _wall_cloud(mesh, n=40_000, zlo=1.0, zhi=5.0):
    pts, _, nrm, _ = sample_mesh_area(*mesh, n, seed=2)
    return pts, nrm, (pts[:, 2] > zlo) & (pts[:, 2] < zhi) & (np.abs(nrm[:, 2]) < 0.1)


def test_cylinder_is_inscribed_and_views_face_the_axis():
    pts, nrm, wall = _wall_cloud(vf.cylinder(4.0, 6.0))
    idx = np.flatnonzero(wall)[::40]
    res = tangent_directions(pts, pts[idx], 1.0, 0.1, 24, 6, 5, 2.0, 25.0)
    assert np.mean(res["yaw_case"] == INSCRIBED) > 0.95
    to_axis = -pts[idx, :2] / np.linalg.norm(pts[idx, :2], axis=1)[:, None]
    cos = np.einsum("nc,nc->n", res["direction"][:, :2], to_axis)
    assert np.mean(cos > 0.99) > 0.95
    assert np.abs(res["direction"][:, 2]).max() < 0.1            # vertical wall: pitch ~ 0


def test_directions_of_a_few_samples_equal_those_among_all(monkeypatch):
    """The sections of a few samples read only the cloud near them: the directions are the
    ones computed with every dense point in the trees (and near_points keeps all points
    within reach)."""
    from skyplan.geometry import tangent

    mesh = vf.merge(*PAVILION, vf.box((9, -2, 0), (12, 2, 3)), vf.ground(15.0))
    pts, _, nrm, _ = sample_mesh_area(*mesh, 60_000, seed=4)
    few = np.flatnonzero(pts[:, 0] > 8.5)[::25]                 # around the shed only
    keep = tangent.near_points(pts, pts[few], 1.5)
    d = cKDTree(pts[few]).query(pts)[0]
    assert np.isin(np.flatnonzero(d <= 1.5), keep).all() and len(keep) < 0.3 * len(pts)
    args = (pts, pts[few], 1.0, 0.1, 24, 6, 5, 2.0, 25.0)
    kw = {"dense_normals": nrm, "sample_normals": nrm[few]}
    for radius in (0.0, 3.0):
        near = tangent_directions(*args, **kw, centroid_radius=radius)
        with monkeypatch.context() as m:
            m.setattr(tangent, "near_points", lambda p, q, r: np.arange(len(p)))
            every = tangent_directions(*args, **kw, centroid_radius=radius)
        for k in ("direction", "yaw_case", "pitch_case"):
            assert np.array_equal(near[k], every[k]), (radius, k)


def test_concave_arc_is_circumscribed():
    """Inside of a half-ring courtyard wall: O lies beyond P from the centroid (AO > AP)."""
    a = np.linspace(np.pi * 0.1, np.pi * 0.9, 4000)
    z = np.random.default_rng(1).random(4000) * 4
    pts = np.stack([8 * np.cos(a), 8 * np.sin(a), z], 1)          # arc around the origin
    mid = np.flatnonzero((np.abs(a - np.pi / 2) < 0.3) & (z > 1) & (z < 3))[::10]
    res = tangent_directions(pts, pts[mid], 1.0, 0.1, 24, 6, 5, 2.0, 25.0)
    assert np.all(res["yaw_case"] == CIRCUMSCRIBED)
    radial = pts[mid, :2] / 8.0                                   # from the centre O to P
    assert np.min(np.einsum("nc,nc->n", res["direction"][:, :2], radial)) > 0.98


def test_ring_courtyard_views_from_inside(tmp_path):
    """Inner courtyard facade: cameras inside the courtyard looking out (circumscribed side).

    The paper's centroid test alone calls a concentric courtyard wall inscribed (A = O); the
    free-space side check corrects it; the normal method gets it directly.
    """
    cfg = coarse_cfg(viewpoints={"selection": "none", "pool_cone_views": 0})
    ws, _ = make_ws(tmp_path, [vf.ring(9.0, 14.0, 5.0)], cfg, ground_half=24.0)
    dense, dn = vp.read_surface(ws)
    inner = np.flatnonzero((np.hypot(dense[:, 0], dense[:, 1]) < 9.05) & (dense[:, 2] > 1)
                           & (dense[:, 2] < 4))[::50]
    raw = tangent_directions(dense, dense[inner], 1.0, 0.2, 24, 6, 5, 2.0, 25.0)
    assert np.mean(raw["yaw_case"] == INSCRIBED) > 0.9            # the documented limitation
    for method in ("tangent", "normal"):
        c = cfg.model_copy(update={"planning": cfg.planning.model_copy(
            update={"method": method})})
        vs = vp.run(ws, c).viewpoints
        tgt = np.array([v.target for v in vs.viewpoints])
        pos = vs.positions
        m = (np.hypot(tgt[:, 0], tgt[:, 1]) < 9.2) & (tgt[:, 2] > 1) & (tgt[:, 2] < 4)
        assert m.sum() >= 10
        assert np.all(np.hypot(pos[m, 0], pos[m, 1]) < 9.0 - c.drone.safety_distance_m + 1e-6)
        dirs = tgt[m] - pos[m]
        radial = tgt[m, :2] / np.linalg.norm(tgt[m, :2], axis=1)[:, None]
        hcos = np.einsum("nc,nc->n", dirs[:, :2], radial) / np.linalg.norm(dirs, axis=1)
        assert np.median(hcos) > 0.9


# --- poses on the pavilion -----------------------------------------------------------------
def _select(vs, pred):
    t = np.array([v.target for v in vs.viewpoints])
    n = np.array([v.normal for v in vs.viewpoints])
    return [v for v, ok in zip(vs.viewpoints, pred(t, n), strict=True) if ok]


@pytest.mark.parametrize("method", ["tangent", "normal"])
def test_plane_wall_yaw_is_minus_normal(pavilion, method):
    ws, cfg = pavilion["ws"], coarse_cfg(planning={"method": method})
    dense, dn = vp.read_surface(ws)
    scene = raycasting_scene(*vp.read_mesh(ws.voxel_mesh))
    from skyplan.formats.voxels import read_voxel_map

    vm = read_voxel_map(ws.occupancy)
    idx = even_subsample(dense, 1.0, seed=0)
    t = dense[idx]
    checked = 0
    idx = idx[np.abs(dn[idx, 2]) < 0.1]
    t = dense[idx]
    for axis in (0, 1):
        for side in (-1.0, 1.0):
            other = 1 - axis
            m = ((np.abs(t[:, axis] - 3 * side) < 0.02) & (np.abs(t[:, other]) < 1.8)
                 & (t[:, 2] > 1.1) & (t[:, 2] < 2.9))
            u, _ = vp.shooting_directions(dense, dn, idx[m], cfg, scene, vm)
            normal = np.zeros(3)
            normal[axis] = side
            want, _ = angles_from_direction(-normal)
            yaw, pitch = angles_from_direction(u)
            assert np.all(np.abs((yaw - float(want) + 180) % 360 - 180) < 3)
            assert np.all(np.abs(pitch) < 5)
            checked += int(m.sum())
    assert checked >= 12


@pytest.mark.parametrize("method", ["tangent", "normal"])
def test_flat_roof_pitch_is_nadir(pavilion, method):
    vs = pavilion[("raw", method)]
    # farther than the section radius (1 m) from every other face: the roof edge (the tangent
    # circle rounds edges) and the eave underside 0.4 m below the roof outside the walls
    # (|x|, |y| > 3), so more than sqrt(1 - 0.4²) = 0.92 m inside the wall lines
    roof = _select(vs, lambda t, n: (n[:, 2] > 0.9) & (t[:, 2] > 4.3)
                   & np.all(np.abs(t[:, :2]) < 2.05, axis=1))
    # 4.1 m x 4.1 m at spacing 2.18 m: 3.5 samples expected, 2-5 by the Poisson-disk draw
    assert len(roof) >= 2
    pitch = np.array([v.pitch_deg for v in roof])
    assert np.median(pitch) < -89.5 and pitch.max() < -85.0


@pytest.mark.parametrize("method", ["tangent", "normal"])
def test_eave_underside_looks_up_within_gimbal(pavilion, method):
    vs = pavilion[("raw", method)]
    cfg = pavilion["cfg"]
    under = _select(vs, lambda t, n: (n[:, 2] < -0.9) & (np.abs(t[:, 2] - 4.0) < 0.05))
    assert len(under) >= 3
    for v in under:
        assert 0 < v.pitch_deg <= cfg.drone.gimbal_pitch_max_deg + 1e-6
        assert v.position[2] < 4.0                                   # below the eave
        assert max(abs(v.position[0]), abs(v.position[1])) > 4.5     # outside the roof edge


@pytest.mark.parametrize("method", ["tangent", "normal"])
def test_selected_views_are_safe_and_cover(pavilion, method):
    vs = pavilion[("sel", method)]
    cfg = pavilion["cfg"]
    mesh = pavilion["mesh"]
    pos = vs.positions
    sc = raycasting_scene(*mesh)
    import open3d as o3d

    dist = sc.compute_distance(o3d.core.Tensor(pos.astype(np.float32))).numpy()
    # inside a closed solid (the merged mesh with the open ground quad confuses the parity)
    inside = np.zeros(len(pos), bool)
    for solid in PAVILION:
        q = o3d.core.Tensor(pos.astype(np.float32))
        inside |= raycasting_scene(*solid).compute_occupancy(q).numpy() > 0
    assert dist.min() >= cfg.drone.safety_distance_m - 1e-3
    assert not inside.any()
    assert np.all(pos[:, 2] >= cfg.drone.min_altitude_m)
    lim = cfg.planning.gsd_max_factor * cfg.planning.gsd_m
    assert all(v.gsd_m <= lim for v in vs.viewpoints)
    assert all(cfg.drone.gimbal_pitch_min_deg - 1e-6 <= v.pitch_deg
               <= cfg.drone.gimbal_pitch_max_deg + 1e-6 for v in vs.viewpoints)
    m = vs.meta
    assert m["selected"] < m["pool"]
    assert m["demand_met_frac"] == 1.0                # every point got min(k, capacity) views
    assert m["points_ge_k_frac_of_coverable"] > 0.97
    assert m["selected"] >= m["lower_bound_views_k_cover"] * 0.5


def test_json_csv_twin_and_meta(pavilion):
    ws = pavilion["ws"]
    vs = read_viewpoints(ws.viewpoints)
    rows = list(csv.DictReader(open(ws.viewpoints_csv)))
    assert len(rows) == len(vs.viewpoints) > 0
    for r, v in zip(rows, vs.viewpoints, strict=True):
        assert int(r["id"]) == v.id
        assert float(r["x"]) == pytest.approx(v.position[0], abs=1e-3)
        assert float(r["yaw_deg"]) == pytest.approx(v.yaw_deg, abs=1e-2)
    for key in ("distance_m", "gsd_m", "spacing_m", "samples", "no_feasible_pose",
                "uncovered_points", "pool", "selected"):
        assert key in vs.meta
    assert "timings_s" not in vs.meta  # wall times live in the manifest only
    assert "timings_s" in read_manifest(ws, "viewpoints")
    # heading/pitch agree with position -> target
    v = vs.viewpoints[0]
    h, p = angles_from_direction(np.subtract(v.target, v.position))
    assert abs(((float(h) - v.yaw_deg) + 180) % 360 - 180) < 0.01 or abs(v.pitch_deg) > 89.9
    assert float(p) == pytest.approx(v.pitch_deg, abs=0.01)


def test_camera_rotations_match_angles_module():
    h = np.array([0.0, 33.0, 200.0, 359.0])
    p = np.array([-90.0, -10.0, 0.0, 25.0])
    R = camera_rotations(h, p)
    for i in range(4):
        assert np.allclose(R[i], camera_rotation(h[i], p[i]))


# --- selection -----------------------------------------------------------------------------
def test_greedy_multicover_meets_demand_and_is_near_optimal():
    from itertools import combinations

    from skyplan.geometry.multicover import greedy_multicover

    rng = np.random.default_rng(4)
    for _ in range(20):
        V, S = 9, 14
        pairs = np.unique(np.stack([rng.integers(0, V, 45), rng.integers(0, S, 45)], 1), axis=0)
        v, s = pairs[:, 0], pairs[:, 1]
        dem = np.minimum(np.bincount(s, minlength=S), 2)
        sel = greedy_multicover(v, s, V, S, dem)
        ch = np.zeros(V, bool)
        ch[sel] = True
        assert np.all(np.bincount(s[ch[v]], minlength=S) >= dem)
        best = next(n for n in range(V + 1) for c in combinations(range(V), n)
                    if np.all(np.bincount(s[np.isin(v, c)], minlength=S) >= dem))
        assert len(sel) <= best + 2                 # greedy + pruning stays close to optimum


def test_parallax_fix_adds_a_wider_view():
    from skyplan.geometry.visibility import Pairs

    # sample 0 seen by views 0, 1 (rays 1 deg apart) and view 2 (30 deg away)
    def ray(deg):
        a = math.radians(deg)
        return [math.sin(a), 0.0, math.cos(a)]

    obs = Pairs(view=np.array([0, 1, 2]), sample=np.array([0, 0, 0]),
                range_m=np.ones(3), cos_inc=np.ones(3),
                ray=np.array([ray(0), ray(1), ray(30)]))
    sel, added = vp._parallax_fix(obs, np.array([0, 1]), 3, 1, 5.0)
    assert added == 1 and sel.tolist() == [0, 1, 2]
    sel, added = vp._parallax_fix(obs, np.array([0, 2]), 3, 1, 5.0)
    assert added == 0 and sel.tolist() == [0, 2]


def test_uncovered_samples_are_counted(pavilion):
    m = pavilion[("sel", "tangent")].meta
    assert m["primary_feasible"] + m["repaired"] + m["no_feasible_pose"] == m["samples"]
    assert m["coverable_points"] + m["uncovered_points"] == m["cover_points"]
    # a gimbal that cannot look below -10 deg sees no horizontal surface within 60 deg: the
    # ray must descend >= 30 deg, more than 0.8 x the half vertical field of view (15 deg)
    # off the axis (at -20 an off-axis target 10 deg below the centre would be valid)
    ws = pavilion["ws"]
    from skyplan.formats.voxels import read_voxel_map

    cfg = coarse_cfg(drone={"gimbal_pitch_min_deg": -10.0})
    dense, dn = vp.read_surface(ws)
    res = vp.plan(dense, dn, read_voxel_map(ws.occupancy), vp.read_mesh(ws.voxel_mesh), cfg)
    m2 = res.stats
    flat = int((np.abs(dn[:, 2]) > 0.99).mean() * m2["samples"])
    assert m2["no_feasible_pose"] >= 0.8 * flat and m2["uncovered_points"] > 0
    assert m2["primary_feasible"] + m2["repaired"] + m2["no_feasible_pose"] == m2["samples"]
    assert all(v.pitch_deg >= -10.0 - 1e-6 for v in res.viewpoints.viewpoints)


def test_planning_config_takes_the_incidence_margin_once():
    cfg = coarse_cfg(viewpoints={"incidence_margin_deg": 12.0})
    pc = vp.planning_config(cfg)
    assert pc.planning.incidence_max_deg == pytest.approx(cfg.planning.incidence_max_deg - 12)
    assert vp.planning_config(pc).planning.incidence_max_deg == pc.planning.incidence_max_deg
    assert cfg.planning.incidence_max_deg == 60.0                       # the input is kept
    with pytest.raises(InputError, match="incidence_margin_deg"):
        vp.planning_config(coarse_cfg(viewpoints={"incidence_margin_deg": 55.0}))


def test_target_bounds_plan_and_report_only_that_surface(pavilion, tmp_path):
    """A block's plan (``viewpoints.target_bounds_xy``) covers its own footprint only; the
    rest of the map still occludes and blocks, and coverage reports on the footprint."""
    import shutil

    from skyplan.geometry.coverage import coverage_on_mesh
    from skyplan.geometry.target import in_target

    ws = Workspace(tmp_path / "half")
    shutil.copytree(pavilion["ws"].root, ws.root)
    for p in (ws.viewpoints, ws.viewpoints_csv):
        p.unlink(missing_ok=True)
    cfg = coarse_cfg(viewpoints={"target_bounds_xy": (-30.0, -30.0, 0.0, 30.0)})
    vs = vp.run(ws, cfg, full=True).viewpoints
    full = pavilion[("sel", "tangent")]
    targets = np.array([v.target for v in vs.viewpoints])
    assert np.all(targets[:, 0] < 0.0) and np.all(in_target(targets, cfg))
    assert 0.35 * len(full.viewpoints) < len(vs.viewpoints) < 0.8 * len(full.viewpoints)
    v, t = pavilion["mesh"]
    rep = coverage_on_mesh(v, t, None, None, vs, cfg, return_samples=True)
    pts = rep["_samples"]["points"]
    assert np.all(pts[:, 0] < 0.0) and rep["frac_ge3"] > 0.9
    whole = coverage_on_mesh(v, t, None, None, vs, pavilion["cfg"])
    assert rep["n_samples"] == pytest.approx(whole["n_samples"], rel=0.1)
    assert rep["area_m2"] == pytest.approx(0.5 * whole["area_m2"], rel=0.1)
    assert whole["frac_ge3"] < 0.75 * rep["frac_ge3"]      # the other half is left to its block


def _views_per_point(vs, pts, nrm, mesh, cfg):
    from skyplan.geometry.visibility import observations

    yaw = np.array([v.yaw_deg for v in vs.viewpoints])
    pitch = np.array([v.pitch_deg for v in vs.viewpoints])
    o = observations(vs.positions, yaw, pitch, cfg.camera, pts, nrm,
                     vp.standoff(cfg)["range_limit_m"], cfg.planning.incidence_max_deg,
                     raycasting_scene(*mesh), 0.5 * cfg.planning.voxel_size_m, geometry=False)
    return np.bincount(o.sample, minlength=len(pts))


def test_structure_targets_leave_the_ground_out(pavilion, tmp_path):
    """``targets: structure`` on the perfect-voxel pavilion (ground: the plane z = 0): no view
    aims at the ground, the ground is told exactly, the structure keeps its >= 3 views with
    far fewer photos than the plan of the whole surface."""
    cfg = coarse_cfg(viewpoints={"targets": "structure"})
    ws, mesh = make_ws(tmp_path, PAVILION, cfg)
    vs = vp.run(ws, cfg).viewpoints
    dense, dn = vp.read_surface(ws)
    truth = (dense[:, 2] < 0.01) & (dn[:, 2] > 0.99)
    assert vs.meta["ground_points"] == int(truth.sum())
    # (a view-graph bridge aims at the graph point nearest its image centre, ground or not)
    bridges = set(vs.meta.get("bridge_ids", []))
    own = [v for v in vs.viewpoints if v.id not in bridges]
    t = np.array([v.target for v in own])
    n = np.array([v.normal for v in own])
    assert not ((t[:, 2] < 0.01) & (n[:, 2] > 0.99)).any()    # wall feet are structure
    every = pavilion[("sel", "tangent")]
    st = ~truth
    c_struct = _views_per_point(vs, dense[st], dn[st], mesh, cfg)
    c_all = _views_per_point(every, dense[st], dn[st], mesh, cfg)
    k = cfg.planning.min_views
    assert (c_struct >= k).mean() >= (c_all >= k).mean() - 0.02
    assert len(vs.viewpoints) < 0.6 * len(every.viewpoints)


def test_feasible_poses_stay_safe_as_stored():
    """A pose on the safety boundary is judged at the position viewpoints.json stores (6
    decimals), which route checks again (district block b07: clearance 1.5000 m at the
    planned position, 1.4999998 m at the stored one, and route refused the plan)."""
    from skyplan.formats.voxels import FREE, VoxelMap

    cfg = coarse_cfg()
    safety = cfg.drone.safety_distance_m

    class Boundary(VoxelMap):
        """Clearance just over the safety distance off the 6-decimal lattice, just under on
        it: the unrounded pose passes, the stored one would not."""

        def clearance(self, points):
            p = np.atleast_2d(points)
            stored = np.all(np.round(p, 6) == p, axis=1)
            return np.where(stored, safety - 2e-7, safety + 2e-7)

    n = 8
    vm = Boundary(state=np.full((n, n, n), FREE, np.uint8), esdf=np.zeros((n, n, n), np.float32),
                  origin=np.zeros(3), voxel_size=1.0)
    cams = np.array([[3.1234567, 3.0, 3.0], [3.25, 3.0, 3.0]])
    down = np.tile([0.0, 0.0, -1.0], (2, 1))
    ok = vp.feasible(cams, cams + 2 * down, down, vm, None, cfg, 0.1)
    assert not ok.any()
