"""`skyplan capture`: photos in flight order, EXIF, poses, planned COLMAP model, bad input."""

from __future__ import annotations

import numpy as np
import pycolmap
import pymap3d
import pytest
from PIL import Image

from skyplan.errors import InputError
from skyplan.formats.images import read_exif, read_poses
from skyplan.formats.routes import read_routes
from skyplan.geometry.angles import world_T_cam
from skyplan.geometry.pinhole import Pinhole
from skyplan.scenes.texture import albedo
from skyplan.steps import capture
from skyplan.workspace import Workspace
from tests.photo_scene import install_test_scene, orbit_routes, small_config
from tests.util import run_cli


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    ws = Workspace(tmp_path_factory.mktemp("cap") / "ws")
    cfg = small_config(160)
    ws.root.mkdir()
    ws.save_config(cfg)
    install_test_scene(ws)
    orbit_routes(ws, rings=((8, 4.5, 1.8), (4, 4.5, 3.4)))
    res = capture.run(ws, cfg)
    return ws, cfg, res


def test_scaled_camera_keeps_fov():
    cfg = small_config(400)
    cam = Pinhole.from_config(cfg.camera, cfg.capture.scale)
    assert cam.width == 400
    full = Pinhole.from_config(cfg.camera, 1.0)
    assert np.isclose(cam.width / cam.fx, full.width / full.fx)  # same horizontal FOV
    assert np.isclose(2 * np.arctan(cam.width / 2 / cam.fx), cfg.camera.hfov_rad)
    d = cam.ray_directions()
    assert d.shape == (cam.height, cam.width, 3)
    uv, z = cam.project(np.eye(4), d[5, 7][None] * 3.0)
    assert np.allclose(uv[0], [7.5, 5.5], atol=1e-3) and np.isclose(z[0], 3.0 * d[5, 7, 2])


def test_capture_writes_photos_in_flight_order(captured):
    ws, cfg, res = captured
    routes = read_routes(ws.routes)
    planned = [(d.id, k, w) for d in routes.drones for k, s in enumerate(d.sorties)
               for w in s.waypoints if w.viewpoint_id is not None]
    poses = read_poses(ws.poses)
    assert res.n_images == len(planned) == len(poses) == 12
    for i, (p, (drone, k, w)) in enumerate(zip(poses, planned, strict=True)):
        assert p.image == f"{i:05d}_{drone}_s{k}.jpg" and (ws.images_dir / p.image).exists()
        assert p.viewpoint_id == w.viewpoint_id and p.drone == drone and p.sortie == k
        assert np.allclose(p.world_T_cam, world_T_cam(w.position, w.yaw_deg, w.pitch_deg))
        with Image.open(ws.images_dir / p.image) as im:
            assert im.size == (p.width, p.height) == (160, 107)


def test_exif_gps_and_focal_round_trip(captured):
    ws, cfg, _ = captured
    g = cfg.geo
    for p in read_poses(ws.poses):
        ex = read_exif(ws.images_dir / p.image, p.width, p.height)
        assert ex.focal_px == pytest.approx(p.K[0, 0], rel=1e-4)
        e, n, u = pymap3d.geodetic2enu(ex.lat, ex.lon, ex.alt, g.lat_deg, g.lon_deg, g.height_m)
        assert np.allclose([e, n, u], p.centre, atol=0.01)
        assert ex.make == cfg.capture.make and ex.model == cfg.camera.name


def test_planned_colmap_model_matches_poses(captured):
    ws, _, _ = captured
    rec = pycolmap.Reconstruction(str(ws.planned_model))
    poses = {p.image: p for p in read_poses(ws.poses)}
    assert rec.num_images() == len(poses)
    for im in rec.images.values():
        p = poses[im.name]
        assert np.allclose(im.projection_center(), p.centre, atol=1e-6)
        assert np.allclose(im.cam_from_world().matrix()[:, :3], p.world_T_cam[:3, :3].T,
                           atol=1e-6)
        cam = rec.cameras[im.camera_id]
        assert np.allclose(cam.calibration_matrix(), p.K, atol=1e-4)


def test_rendered_pixels_show_the_textured_surface(captured):
    """A ground point projected into a photo has the texture's colour there (shaded)."""
    ws, cfg, _ = captured
    p = read_poses(ws.poses)[0]
    img = np.asarray(Image.open(ws.images_dir / p.image), dtype=float) / 255.0
    cam = Pinhole.from_config(cfg.camera, cfg.capture.scale)
    # the sky is above the horizon, the object's centre in the middle
    assert np.allclose(img[0, 0], cfg.capture.sky_rgb, atol=0.03)
    assert not np.allclose(img[p.height // 2, p.width // 2], cfg.capture.sky_rgb, atol=0.1)
    # bottom-row pixels see the ground (z = 0) in front of the object: their rendered colour
    # is albedo x shading of the ray's ground intersection, up to JPEG loss
    rng = np.random.default_rng(0)
    u = rng.integers(3, p.width - 3, 40)
    v = rng.integers(p.height - 8, p.height - 2, 40)
    d = cam.ray_directions()[v, u] @ p.world_T_cam[:3, :3].T
    t = -p.centre[2] / d[:, 2]
    pts = p.centre + d * t[:, None]
    assert np.all(t > 0) and np.all(np.abs(pts[:, :2]).max(axis=1) < 6)
    fwd = p.world_T_cam[:3, 2]
    z = t * (d @ fwd)
    sun = np.array(cfg.capture.sun_elevation_deg)
    shade = cfg.capture.ambient + (1 - cfg.capture.ambient) * np.sin(np.radians(sun))
    footprint = t / cam.fx / np.maximum(np.abs(d[:, 2]), 0.25)
    expect = albedo(pts, 7, footprint_m=footprint) * shade
    got = img[v, u]
    assert z.min() > 0
    assert np.median(np.abs(got - expect)) < 0.04
    assert np.corrcoef(got.ravel(), expect.ravel())[0, 1] > 0.9


def test_capture_cli_and_bad_input(captured, tmp_path):
    ws, cfg, _ = captured
    proc = run_cli("capture", ws.root)
    assert proc.returncode == 0, proc.stderr
    assert "captured 12 photos 160x107" in proc.stderr
    # no ground truth: one line, non-zero exit, nothing written
    ws2 = Workspace(tmp_path / "ws2")
    ws2.root.mkdir()
    ws2.save_config(cfg)
    orbit_routes(ws2, rings=((4, 4.5, 1.8),))
    proc = run_cli("capture", ws2.root)
    assert proc.returncode != 0 and "ground-truth" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not ws2.images_dir.exists()
    # no routes
    ws3 = Workspace(tmp_path / "ws3")
    ws3.root.mkdir()
    ws3.save_config(cfg)
    install_test_scene(ws3)
    with pytest.raises(InputError, match="routes"):
        capture.run(ws3, cfg)
    assert not ws3.images_dir.exists()
