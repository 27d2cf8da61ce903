"""`skyplan capture`: the simulated camera photographs the ground-truth scene along the routes.

Every waypoint with a viewpoint id, in flight order (drones -> sorties -> waypoints), becomes a
JPEG rendered by :class:`~skyplan.geometry.render.Renderer` through the configured camera at
``capture.scale``, with EXIF (focal length, focal-plane resolution, GPS from the workspace geo
origin). Also writes ``poses.json`` and the planned COLMAP text model. The images folder is
written atomically: a failed capture leaves the previous one untouched.
"""

from __future__ import annotations

import calendar
import io
import time
from dataclasses import dataclass

import numpy as np
import pymap3d
from PIL import Image

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.images import (
    PoseRecord,
    image_name,
    make_exif,
    write_colmap_text_model,
    write_poses,
)
from skyplan.formats.meshes import read_mesh
from skyplan.geometry.angles import world_T_cam
from skyplan.geometry.pinhole import Pinhole
from skyplan.geometry.render import Renderer
from skyplan.pipeline import record
from skyplan.ui import track
from skyplan.workspace import Workspace, atomic_dir, read_json


@dataclass
class CaptureResult:
    n_images: int
    width: int
    height: int
    gsd_scale: float
    wall_s: float
    images_per_s: float
    cpu_s_per_image: float


@dataclass
class Shot:
    drone: str
    sortie: int
    viewpoint_id: int
    position: np.ndarray
    yaw_deg: float
    pitch_deg: float


def flight_shots(ws: Workspace) -> list[Shot]:
    """Photo positions in flight order: drones -> sorties -> waypoints with a viewpoint id."""
    routes = ws.load_routes()
    return [Shot(drone=d.id, sortie=k, viewpoint_id=int(w.viewpoint_id),
                 position=np.asarray(w.position, dtype=float), yaw_deg=w.yaw_deg,
                 pitch_deg=w.pitch_deg)
            for d in routes.drones for k, s in enumerate(d.sorties) for w in s.waypoints
            if w.viewpoint_id is not None]


def load_ground_truth(ws: Workspace) -> tuple[np.ndarray, np.ndarray, int]:
    """GT mesh vertices, triangles and texture seed from the workspace scene folder."""
    if not ws.gt_mesh.exists():
        raise InputError("no ground-truth scene", str(ws.gt_mesh),
                         "install one first (skyplan init --scene NAME)")
    V, F = read_mesh(ws.gt_mesh, "ground-truth mesh", "reinstall the scene")
    info = read_json(ws.scene_info, "scene info") if ws.scene_info.exists() else {}
    seed = int(info.get("texture_seed", 0))
    return V, F, seed


def make_renderer(ws: Workspace, cfg: SkyplanConfig) -> Renderer:
    v, t, seed = load_ground_truth(ws)
    c = cfg.capture
    return Renderer(v, t, seed, Pinhole.from_config(cfg.camera, c.scale),
                    sun_azimuth_deg=c.sun_azimuth_deg, sun_elevation_deg=c.sun_elevation_deg,
                    ambient=c.ambient, sky_rgb=c.sky_rgb, supersample=c.supersample)


def encode_jpeg(img: np.ndarray, quality: int, exif: bytes) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=quality, exif=exif)
    return buf.getvalue()


def run(ws: Workspace, cfg: SkyplanConfig) -> CaptureResult:
    """Render one photo per planned viewpoint, in flight order, into ``WS/images/``."""
    started = time.time()
    shots = flight_shots(ws)
    if not shots:
        raise InputError("routes contain no viewpoints to photograph", str(ws.routes),
                         "rerun `skyplan route`")
    renderer = make_renderer(ws, cfg)
    cam = renderer.camera
    geo = cfg.geo
    enu = np.stack([s.position for s in shots])
    lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2],
                                         geo.lat_deg, geo.lon_deg, geo.height_m)
    t0 = calendar.timegm(time.strptime(cfg.capture.start_time_utc, "%Y-%m-%dT%H:%M:%S"))
    poses: list[PoseRecord] = []
    t_render = time.time()
    cpu0 = time.process_time()
    with atomic_dir(ws.images_dir) as tmp:
        for i, s in enumerate(track(shots, "capture")):
            T = world_T_cam(s.position, s.yaw_deg, s.pitch_deg)
            img = renderer.render(T)
            name = image_name(i, s.drone, s.sortie)
            exif = make_exif(cam.width, cam.height, cfg.camera.focal_mm,
                             cfg.camera.sensor_width_mm, cfg.camera.sensor_height_mm,
                             cfg.capture.make, cfg.camera.name, float(lat[i]), float(lon[i]),
                             float(alt[i]), heading_deg=s.yaw_deg,
                             timestamp=t0 + i * cfg.drone.capture_s)
            (tmp / name).write_bytes(encode_jpeg(img, cfg.capture.jpeg_quality, exif))
            poses.append(PoseRecord(image=name, viewpoint_id=s.viewpoint_id, drone=s.drone,
                                    sortie=s.sortie, world_T_cam=T, K=cam.K, width=cam.width,
                                    height=cam.height))
        write_poses(tmp / ws.poses.name, poses)
        write_colmap_text_model(tmp / ws.planned_model.name, poses)
    wall = time.time() - t_render
    cpu = (time.process_time() - cpu0) / len(poses)
    outputs = [ws.images_dir]
    record(ws, "capture", cfg, started, outputs=outputs,
           extra={"n_images": len(poses), "width": cam.width, "height": cam.height,
                             "images_per_s": round(len(poses) / max(wall, 1e-9), 3),
                             "cpu_s_per_image": round(cpu, 4)})
    return CaptureResult(n_images=len(poses), width=cam.width, height=cam.height,
                         gsd_scale=1.0 / cfg.capture.scale, wall_s=wall,
                         images_per_s=len(poses) / max(wall, 1e-9), cpu_s_per_image=cpu)

