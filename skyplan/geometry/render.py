"""Headless photo renderer: ray casting of a triangle mesh with a procedural solid texture.

Colour = albedo(hit point) x (ambient + (1 - ambient) * max(0, n . sun)), two-sided surfaces,
sky colour where the ray hits nothing. Rays come from :class:`~skyplan.geometry.pinhole.Pinhole`
and are cast in one batch with Open3D's ``RaycastingScene`` (Embree). The texture is filtered by
the pixel footprint (distance x pixel angle / cos incidence), optionally also supersampled.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from skyplan.geometry.angles import direction_from_angles
from skyplan.geometry.jit import default_threads
from skyplan.geometry.pinhole import Pinhole
from skyplan.geometry.visibility import raycasting_scene
from skyplan.scenes.texture import albedo


class Renderer:
    """Renders photos of one mesh through one camera."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, texture_seed: int,
                 camera: Pinhole, sun_azimuth_deg: float = 135.0,
                 sun_elevation_deg: float = 50.0, ambient: float = 0.35,
                 sky_rgb: tuple[float, float, float] = (0.62, 0.74, 0.90),
                 supersample: int = 1):
        self.scene = raycasting_scene(vertices, triangles)
        self.seed = int(texture_seed)
        self.camera = camera
        self.ss = int(supersample)
        self.sun = direction_from_angles(sun_azimuth_deg, sun_elevation_deg).astype(np.float32)
        self.ambient = np.float32(ambient)
        self.sky = np.asarray(sky_rgb, dtype=np.float32)
        self._dirs_soa = np.ascontiguousarray(camera.ray_directions(self.ss).reshape(-1, 3).T)
        self._pixel_angle = np.float32(camera.pixel_angle_rad)

    def render(self, world_T_cam: np.ndarray) -> np.ndarray:
        """RGB image (H, W, 3) uint8 seen from an OpenCV ``world_T_cam`` pose."""
        R = world_T_cam[:3, :3].astype(np.float32)
        origin = world_T_cam[:3, 3].astype(np.float32)
        dc = self._dirs_soa
        rays = np.empty((dc.shape[1], 6), dtype=np.float32)
        rays[:, :3] = origin
        for k in range(3):  # world directions, component by component (contiguous maths)
            rays[:, 3 + k] = R[k, 0] * dc[0] + R[k, 1] * dc[1] + R[k, 2] * dc[2]
        ans = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=default_threads())
        t = ans["t_hit"].numpy()
        hit = np.flatnonzero(np.isfinite(t))
        img = np.empty((t.shape[0], 3), dtype=np.float32)
        img[:] = self.sky
        if hit.size:
            th = t[hit]
            dh = rays[hit, 3:]
            n = ans["primitive_normals"].numpy()[hit]
            cos_v = (n * dh).sum(axis=1)
            sign = np.where(cos_v > 0, np.float32(-1.0), np.float32(1.0))  # face the camera
            pts = origin + dh * th[:, None]
            footprint = th * (self._pixel_angle / self.ss) / np.maximum(np.abs(cos_v), 0.25)
            col = albedo(pts, self.seed, footprint_m=footprint)
            lam = np.clip((n @ self.sun) * sign, 0.0, 1.0)
            col *= (self.ambient + (1.0 - self.ambient) * lam)[:, None]
            img[hit] = col
        cam = self.camera
        img = img.reshape(cam.height * self.ss, cam.width * self.ss, 3)
        if self.ss > 1:
            img = img.reshape(cam.height, self.ss, cam.width, self.ss, 3).mean(axis=(1, 3))
        return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
