"""`skyplan baseline`: each pattern's geometry (overlap spacing, GSD altitude, safety distance),
drop counting, voxel-map geometry and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from skyplan.config import SkyplanConfig
from skyplan.formats.viewpoints import read_viewpoints
from skyplan.geometry.angles import direction_from_angles, world_T_cam
from skyplan.manifest import is_fresh
from tests.box_scene import box_building, write_box_scene, write_box_voxels
from tests.util import run_cli

GSD = 0.0015  # coarse: stand-off ~14 m, a few dozen images per grid
TOP = 3.4  # roof top of the box building (wall 3.0 + roof slab 0.4)


def _make_ws(tmp: Path, name: str, baseline: dict | None = None, drone: dict | None = None,
             voxels: bool = False, strays: int = 0) -> Path:
    root = tmp / name
    cfg = {"planning": {"gsd_m": GSD}, "baseline": baseline or {}, "drone": drone or {}}
    cfg_file = tmp / f"{name}.yaml"
    cfg_file.write_text(yaml.safe_dump(cfg))
    run_cli("init", root, "--config", cfg_file, check=True)
    write_box_scene(root)
    if voxels:
        write_box_voxels(root, strays=strays)
    return root


def _cfg(root: Path) -> SkyplanConfig:
    from skyplan.workspace import Workspace

    return Workspace(root).load_config()


def _gt_distance(points: np.ndarray) -> np.ndarray:
    """Independent distance of points to the box building's ground-truth mesh (open3d)."""
    import open3d as o3d

    v, t, _ = box_building()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                        o3d.core.Tensor(t.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _footprint_on_plane(pos, heading, pitch, cam, plane_z: float) -> np.ndarray:
    """The image's four corner rays intersected with the plane z = plane_z (4, 2)."""
    T = world_T_cam(np.asarray(pos), heading, pitch)
    w, h = cam.width_px, cam.height_px
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    rays_cam = np.column_stack([(corners[:, 0] - w / 2) / cam.fx_px,
                                (corners[:, 1] - h / 2) / cam.fy_px, np.ones(4)])
    rays = rays_cam @ T[:3, :3].T
    s = (plane_z - pos[2]) / rays[:, 2]
    return (np.asarray(pos)[None, :2] + s[:, None] * rays[:, :2])


def _check_safe(root: Path) -> None:
    vs = read_viewpoints(root / "viewpoints.json")
    cfg = _cfg(root)
    d = _gt_distance(vs.positions)
    assert d.min() >= cfg.drone.safety_distance_m - 1e-3, d.min()
    z = vs.positions[:, 2]
    assert z.min() >= cfg.drone.min_altitude_m and z.max() <= cfg.drone.max_altitude_m


def _line_spacings(pos: np.ndarray, axis: int) -> tuple[float, float, list[np.ndarray]]:
    """Median photo spacing along the flight lines and spacing between lines (lines have a
    constant coordinate ``axis``), and the lines' pose indices in flight order."""
    key = np.round(pos[:, axis], 3)
    lines = [np.flatnonzero(key == k) for k in dict.fromkeys(key)]
    along = np.concatenate([np.linalg.norm(np.diff(pos[ix], axis=0), axis=1) for ix in lines])
    cross = np.abs(np.diff([pos[ix[0], axis] for ix in lines]))
    return float(np.median(along)), float(np.median(cross)), lines


def test_lawnmower_spacing_gsd_and_overlap(tmp_path):
    root = _make_ws(tmp_path, "lm")
    proc = run_cli("baseline", root, "--pattern", "lawnmower")
    assert proc.returncode == 0, proc.stderr
    vs = read_viewpoints(root / "viewpoints.json")
    cfg = _cfg(root)
    cam, pl = cfg.camera, cfg.planning
    assert vs.source == "lawnmower" and (root / "viewpoints.csv").exists()
    assert (root / "manifests" / "baseline.json").exists()
    from skyplan.steps.baseline import baseline_pattern, run
    from skyplan.workspace import Workspace

    ws = Workspace(root)
    assert baseline_pattern(ws) == "lawnmower"
    assert run(ws, cfg).pattern == "lawnmower"  # reuses the recorded pattern
    assert is_fresh(ws, "baseline", cfg)
    assert np.allclose([v.pitch_deg for v in vs.viewpoints], -90.0)
    pos = vs.positions
    # altitude gives the stated GSD on the roof: GSD = (z - roof) * pixel pitch / f
    gsd = (pos[:, 2] - TOP) * cam.pixel_pitch_m / (cam.focal_mm * 1e-3)
    assert np.allclose(gsd, GSD, rtol=0.01)
    # footprint is wider (x) than deep (y): lines run east-west (heading 90 / 270)
    assert set(np.round([v.yaw_deg for v in vs.viewpoints]) % 360) <= {90.0, 270.0}
    along, cross, lines = _line_spacings(pos, axis=1)
    assert len(lines) >= 2 and all(len(ix) >= 2 for ix in lines)
    d = GSD * cam.focal_mm * 1e-3 / cam.pixel_pitch_m
    W, H = d * cam.sensor_width_mm / cam.focal_mm, d * cam.sensor_height_mm / cam.focal_mm
    assert along == pytest.approx(H * (1 - pl.overlap_front), rel=0.10)
    assert cross == pytest.approx(W * (1 - pl.overlap_side), rel=0.10)
    # the overlap measured from the camera model: consecutive image footprints on the roof
    a, b = lines[0][0], lines[0][1]
    fa = _footprint_on_plane(pos[a], vs.viewpoints[a].yaw_deg, -90.0, cam, TOP)
    fb = _footprint_on_plane(pos[b], vs.viewpoints[b].yaw_deg, -90.0, cam, TOP)
    len_x = np.ptp(fa[:, 0])
    overlap_x = (min(fa[:, 0].max(), fb[:, 0].max()) - max(fa[:, 0].min(), fb[:, 0].min())) / len_x
    assert overlap_x == pytest.approx(pl.overlap_front, rel=0.10)
    l0, l1 = lines[0][0], lines[1][0]
    f0 = _footprint_on_plane(pos[l0], vs.viewpoints[l0].yaw_deg, -90.0, cam, TOP)
    f1 = _footprint_on_plane(pos[l1], vs.viewpoints[l1].yaw_deg, -90.0, cam, TOP)
    len_y = np.ptp(f0[:, 1])
    overlap_y = (min(f0[:, 1].max(), f1[:, 1].max()) - max(f0[:, 1].min(), f1[:, 1].min())) / len_y
    assert overlap_y == pytest.approx(pl.overlap_side, rel=0.10)
    # the grid covers the footprint plus the margin
    m = cfg.baseline.margin_m
    assert pos[:, 0].min() <= -5.2 - m + 1e-6 + along and pos[:, 0].max() >= 5.2 + m - along
    _check_safe(root)


def test_double_grid_crossed_and_tilted(tmp_path):
    root = _make_ws(tmp_path, "dg")
    assert run_cli("baseline", root, "-p", "double-grid").returncode == 0
    vs = read_viewpoints(root / "viewpoints.json")
    cfg = _cfg(root)
    tilt = cfg.baseline.double_grid_tilt_deg
    routes = vs.meta["routes"]
    assert set(routes) == {"grid-1", "grid-2"}
    assert np.allclose([v.pitch_deg for v in vs.viewpoints], -90.0 + tilt)
    heads = np.round([v.yaw_deg for v in vs.viewpoints]) % 180
    n1 = routes["grid-1"]
    assert set(heads[:n1]) == {90.0} and set(heads[n1:]) == {0.0}  # crossed lines
    # the optical axis meets the roof plane at the GSD distance
    d = cfg.camera.distance_for_gsd(GSD)
    dirs = direction_from_angles([v.yaw_deg for v in vs.viewpoints],
                                 [v.pitch_deg for v in vs.viewpoints])
    slant = (TOP - vs.positions[:, 2]) / dirs[:, 2]
    assert np.allclose(slant, d, rtol=0.01)
    along, cross, _ = _line_spacings(vs.positions[:n1], axis=1)
    W, H = cfg.camera.footprint_m(d)
    assert along == pytest.approx(H * (1 - cfg.planning.overlap_front), rel=0.10)
    assert cross == pytest.approx(W * (1 - cfg.planning.overlap_side), rel=0.10)
    _check_safe(root)


def test_oblique_five_routes(tmp_path):
    root = _make_ws(tmp_path, "ob")
    assert run_cli("baseline", root, "-p", "oblique").returncode == 0
    vs = read_viewpoints(root / "viewpoints.json")
    cfg = _cfg(root)
    tilt = cfg.baseline.oblique_tilt_deg
    assert set(vs.meta["routes"]) == {"nadir", "oblique-N", "oblique-E", "oblique-S",
                                      "oblique-W"}
    yaw = np.array([v.yaw_deg for v in vs.viewpoints])
    pitch = np.array([v.pitch_deg for v in vs.viewpoints])
    obl = ~np.isclose(pitch, -90.0)
    assert np.allclose(pitch[obl], -90.0 + tilt)
    counts = {h: int(np.sum(np.isclose(yaw[obl], h))) for h in (0.0, 90.0, 180.0, 270.0)}
    assert all(c > 0 for c in counts.values()) and sum(counts.values()) == obl.sum()
    d = cfg.camera.distance_for_gsd(GSD)
    dirs = direction_from_angles(yaw, pitch)
    assert np.allclose((TOP - vs.positions[:, 2]) / dirs[:, 2], d, rtol=0.01)
    # north-looking route: images start far enough south to see the south facade to the ground
    north = obl & np.isclose(yaw, 0.0)
    aim_y = vs.positions[north, 1] + d * dirs[north, 1]
    assert aim_y.min() <= -4.2 - cfg.baseline.margin_m - TOP * math.tan(math.radians(tilt)) + 1.0
    pn = vs.positions[north]
    along, cross, _ = _line_spacings(pn, axis=0)
    W, H = cfg.camera.footprint_m(d)
    assert along == pytest.approx(H * (1 - cfg.planning.overlap_front), rel=0.10)
    assert cross == pytest.approx(W * (1 - cfg.planning.overlap_side), rel=0.10)
    _check_safe(root)


def test_orbit_rings_angle_step_and_gsd(tmp_path):
    root = _make_ws(tmp_path, "orb")
    assert run_cli("baseline", root, "-p", "orbit").returncode == 0
    vs = read_viewpoints(root / "viewpoints.json")
    cfg = _cfg(root)
    d = cfg.camera.distance_for_gsd(GSD)
    pos = vs.positions
    r = np.hypot(pos[:, 0], pos[:, 1])
    circum = math.hypot(10.4, 8.4) / 2
    assert np.allclose(r, circum + d, atol=1e-3)
    # every pose at least the GSD distance from the footprint box: GSD no finer than asked
    gap = np.hypot(np.maximum(np.abs(pos[:, 0]) - 5.2, 0), np.maximum(np.abs(pos[:, 1]) - 4.2, 0))
    assert gap.min() >= d - 1e-3
    heights = np.unique(np.round(pos[:, 2], 4))
    assert len(heights) >= 2 and heights.max() == pytest.approx(TOP, abs=1e-3)
    H = cfg.camera.footprint_m(d)[1]
    assert np.diff(heights).max() <= H * (1 - cfg.planning.overlap_side) * 1.10
    ring = pos[np.isclose(pos[:, 2], heights[0])]
    ang = np.degrees(np.arctan2(ring[:, 1], ring[:, 0]))
    step = np.abs((np.diff(ang) + 180) % 360 - 180)
    assert np.allclose(step, cfg.baseline.orbit_angle_step_deg, atol=1e-3)
    # cameras look at the centre axis
    dirs = direction_from_angles([v.yaw_deg for v in vs.viewpoints],
                                 [v.pitch_deg for v in vs.viewpoints])
    inward = -pos[:, :2] / r[:, None]
    horiz = dirs[:, :2] / np.linalg.norm(dirs[:, :2], axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", inward, horiz).min() > 0.999
    assert np.allclose([v.gsd_m for v in vs.viewpoints],
                       [cfg.camera.gsd_at(v.distance_m) for v in vs.viewpoints])
    _check_safe(root)


def test_unsafe_and_low_poses_are_dropped_and_counted(tmp_path):
    # a ring through the eaves and a ring below the lowest altitude
    root = _make_ws(tmp_path, "drop", baseline={"orbit_radii_m": [6.0],
                                                "orbit_heights_m": [1.0, 3.2, 8.0]})
    proc = run_cli("baseline", root, "-p", "orbit")
    assert proc.returncode == 0, proc.stderr
    vs = read_viewpoints(root / "viewpoints.json")
    cfg = _cfg(root)
    n = 36
    ang = np.radians(-90.0 + np.arange(n) * 10.0)
    ring = np.column_stack([6 * np.cos(ang), 6 * np.sin(ang), np.full(n, 3.2)])
    unsafe = int((_gt_distance(ring) < cfg.drone.safety_distance_m).sum())
    high = np.column_stack([6 * np.cos(ang), 6 * np.sin(ang), np.full(n, 8.0)])
    unsafe += int((_gt_distance(high) < cfg.drone.safety_distance_m).sum())
    assert unsafe > 0
    assert vs.meta["dropped"] == {"altitude": n, "gimbal": 0, "safety": unsafe}
    assert len(vs.viewpoints) == 3 * n - n - unsafe
    assert "dropped" in proc.stderr
    _check_safe(root)


def test_all_poses_above_ceiling_is_an_error_without_output(tmp_path):
    root = _make_ws(tmp_path, "ceil", drone={"max_altitude_m": 10.0})
    proc = run_cli("baseline", root, "-p", "lawnmower")
    assert proc.returncode == 3
    assert proc.stderr.count("\n") == 1 and "altitude" in proc.stderr
    assert not (root / "viewpoints.json").exists()


def test_voxel_map_geometry_is_used_when_present(tmp_path):
    root = _make_ws(tmp_path, "vox", voxels=True, strays=6)
    assert run_cli("baseline", root, "-p", "lawnmower").returncode == 0
    vs = read_viewpoints(root / "viewpoints.json")
    assert vs.meta["geometry"] == "voxels"
    assert vs.meta["geometry_inputs"] == ["voxels/occupancy.npz"]
    # footprint and roof from the voxels, within a voxel of the truth
    assert np.allclose(vs.meta["footprint_min"], [-5.2, -4.2], atol=0.5)
    assert np.allclose(vs.meta["footprint_max"], [5.2, 4.2], atol=0.5)
    assert vs.meta["roof_top_z"] == pytest.approx(TOP, abs=0.5)
    assert vs.meta["stray_voxels_ignored"] == 6  # isolated fusion noise does not widen the grid
    # targets: first hit of the optical axis on the voxel map (roof or ground)
    tz = np.array([v.target[2] for v in vs.viewpoints])
    assert np.all((np.abs(tz - TOP) < 0.6) | (np.abs(tz) < 0.6))
    _check_safe(root)
    # forcing the ground truth changes the geometry source
    cfg = yaml.safe_load((root / "skyplan.yaml").read_text())
    cfg["baseline"]["geometry"] = "gt"
    (root / "skyplan.yaml").write_text(yaml.safe_dump(cfg))
    assert run_cli("baseline", root, "-p", "lawnmower").returncode == 0
    assert json.loads((root / "viewpoints.json").read_text())["meta"]["geometry"] == "gt"


def test_bad_input(tmp_path):
    root = _make_ws(tmp_path, "bad")
    proc = run_cli("baseline", root, "-p", "spiral")
    assert proc.returncode == 2 and "unknown pattern" in proc.stderr
    assert proc.stderr.count("\n") == 1
    empty = tmp_path / "empty"
    run_cli("init", empty, check=True)
    proc = run_cli("baseline", empty, "-p", "lawnmower")
    assert proc.returncode == 2 and "no scene geometry" in proc.stderr
    proc = run_cli("baseline", tmp_path / "nowhere", "-p", "lawnmower")
    assert proc.returncode == 2 and "not a skyplan workspace" in proc.stderr
    assert not (empty / "viewpoints.json").exists()
    # a viewpoints.json not written by `baseline` is not a baseline's
    from skyplan.steps.baseline import baseline_pattern
    from skyplan.workspace import Workspace

    assert run_cli("baseline", root, "-p", "orbit").returncode == 0
    vp = root / "viewpoints.json"
    vp.write_text(vp.read_text().replace('"orbit"', '"skyplan"'))
    assert baseline_pattern(Workspace(root)) is None
