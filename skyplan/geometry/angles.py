"""Heading/pitch conventions and camera poses — the one place that converts angles.

World frame: local ENU (x east, y north, z up). Heading: degrees, 0 = north, clockwise
positive (compass / DJI). Gimbal pitch: degrees, 0 = horizon, -90 = nadir, positive up.
Cameras: OpenCV (x right, y down, z forward); poses are ``world_T_cam`` 4x4.
"""

from __future__ import annotations

import numpy as np


def heading_from_atan2(theta_rad: np.ndarray | float) -> np.ndarray | float:
    """Paper's yaw ``atan2(dy, dx)`` (math angle from east, counter-clockwise) -> heading deg."""
    return np.mod(90.0 - np.degrees(theta_rad), 360.0)


def angles_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Viewing directions (..., 3) in ENU -> (heading_deg in [0, 360), pitch_deg in [-90, 90])."""
    d = np.asarray(d, dtype=float)
    heading = np.mod(np.degrees(np.arctan2(d[..., 0], d[..., 1])), 360.0)
    horiz = np.hypot(d[..., 0], d[..., 1])
    pitch = np.degrees(np.arctan2(d[..., 2], horiz))
    return heading, pitch


def direction_from_angles(heading_deg: np.ndarray | float,
                          pitch_deg: np.ndarray | float) -> np.ndarray:
    """(heading, pitch) in degrees -> unit viewing directions (..., 3) in ENU."""
    h = np.radians(np.asarray(heading_deg, dtype=float))
    p = np.radians(np.asarray(pitch_deg, dtype=float))
    return np.stack([np.sin(h) * np.cos(p), np.cos(h) * np.cos(p), np.sin(p)], axis=-1)


def camera_rotation(heading_deg: float, pitch_deg: float) -> np.ndarray:
    """``world_R_cam`` (3x3) for an OpenCV camera looking along (heading, pitch), no roll.

    Camera x (right) stays horizontal; at nadir (pitch -90) image up points along the heading.
    """
    h = np.radians(heading_deg)
    z = direction_from_angles(heading_deg, pitch_deg)
    x = np.array([np.cos(h), -np.sin(h), 0.0])  # right of the heading, horizontal
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def world_T_cam(position: np.ndarray, heading_deg: float, pitch_deg: float) -> np.ndarray:
    """4x4 pose of an OpenCV camera at ``position`` looking along (heading, pitch)."""
    T = np.eye(4)
    T[:3, :3] = camera_rotation(heading_deg, pitch_deg)
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def angle_diff_deg(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray | float:
    """Smallest signed difference a - b in degrees, in [-180, 180)."""
    return np.mod(np.asarray(a) - np.asarray(b) + 180.0, 360.0) - 180.0
