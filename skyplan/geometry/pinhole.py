"""The photo camera as a pinhole model rendered at a scale: intrinsics, rays, projection.

Scaling multiplies the pixel counts only, so the field of view is unchanged and the ground
sampling distance per rendered pixel is exactly ``gsd_full / scale``. Pixel centres sit at
integer + 0.5 (COLMAP's convention), the principal point at the image centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyplan.config.core import CameraConfig


@dataclass(frozen=True)
class Pinhole:
    """A distortion-free OpenCV pinhole camera."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    sensor_width_mm: float
    focal_mm: float

    @classmethod
    def from_config(cls, cam: CameraConfig, scale: float = 1.0) -> Pinhole:
        """The configured camera with ``scale`` applied to its pixel counts (FOV exact)."""
        w = max(8, int(round(cam.width_px * scale)))
        h = max(8, int(round(cam.height_px * scale)))
        fx = cam.focal_mm / cam.sensor_width_mm * w
        fy = cam.focal_mm / cam.sensor_height_mm * h
        return cls(width=w, height=h, fx=fx, fy=fy, cx=w / 2.0, cy=h / 2.0,
                   sensor_width_mm=cam.sensor_width_mm, focal_mm=cam.focal_mm)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def pixel_angle_rad(self) -> float:
        """Angle subtended by one pixel at the image centre."""
        return 1.0 / self.fx

    def ray_directions(self, supersample: int = 1) -> np.ndarray:
        """Unit ray directions in the camera frame, (H*s, W*s, 3) float32, row-major."""
        s = int(supersample)
        u = (np.arange(self.width * s, dtype=np.float32) + 0.5) / s
        v = (np.arange(self.height * s, dtype=np.float32) + 0.5) / s
        x = (u - np.float32(self.cx)) / np.float32(self.fx)
        y = (v - np.float32(self.cy)) / np.float32(self.fy)
        d = np.empty((v.size, u.size, 3), dtype=np.float32)
        d[..., 0] = x[None, :]
        d[..., 1] = y[:, None]
        d[..., 2] = 1.0
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        return d

    def project(self, world_T_cam: np.ndarray, points: np.ndarray) -> tuple[np.ndarray,
                                                                             np.ndarray]:
        """World points (N,3) -> pixel coordinates (N,2) and depth along the optical axis."""
        R = world_T_cam[:3, :3]
        t = world_T_cam[:3, 3]
        pc = (np.asarray(points, dtype=float) - t) @ R
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * pc[:, 0] / z + self.cx, self.fy * pc[:, 1] / z + self.cy],
                          axis=1)
        return uv, z
