"""CPU ray casting of z-depth from pinhole cameras against a triangle mesh (Open3D).

Used by the simulated scanning ball and by tests that need ground-truth depth. Cameras are
OpenCV pinholes (x right, y down, z forward) with ``world_T_cam`` poses. Pixel ``(u, v)``
covers ``[u, u+1) x [v, v+1)`` of the image coordinates K projects to, and its ray passes
through the pixel centre ``(u + 0.5, v + 0.5)`` — the convention of Open3D's TSDF integration
(which reads pixel ``floor(u)``) and ray casting, and of COLMAP.
"""

from __future__ import annotations

import numpy as np

from skyplan.geometry.angles import direction_from_angles

# The six cube faces of the scanning ball, relative to its heading: (heading offset, pitch).
CUBE_FACES = ((0.0, 0.0), (90.0, 0.0), (180.0, 0.0), (270.0, 0.0), (0.0, 90.0), (0.0, -90.0))


def cube_face_K(resolution: int) -> np.ndarray:
    """Intrinsics of a square 90-degree pinhole face: the six faces tile the sphere exactly."""
    f = c = resolution / 2.0  # the face spans [0, resolution] = +-45 degrees
    return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


_FACE_DH = np.array([f[0] for f in CUBE_FACES])
_FACE_PITCH = np.array([f[1] for f in CUBE_FACES])


def cube_face_poses(position: np.ndarray, heading_deg: float = 0.0) -> np.ndarray:
    """``world_T_cam`` (6, 4, 4) of the six cube faces of a rig at ``position``: each face's
    :func:`~skyplan.geometry.angles.camera_rotation`, the six at once (the same elementwise
    arithmetic, so the same bits)."""
    h = float(heading_deg) + _FACE_DH
    hr = np.radians(h)
    z = direction_from_angles(h, _FACE_PITCH)
    x = np.stack([np.cos(hr), -np.sin(hr), np.zeros(len(h))], axis=1)
    y = np.cross(z, x)
    T = np.tile(np.eye(4), (len(CUBE_FACES), 1, 1))
    T[:, :3, :3] = np.stack([x, y, z], axis=2)
    T[:, :3, 3] = np.asarray(position, float)
    return T


def pixel_directions(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Camera-frame ray directions (H, W, 3) through the pixel centres, with unit z (so the
    ray parameter of a hit is its z-depth)."""
    u, v = np.meshgrid(np.arange(width, dtype=float) + 0.5, np.arange(height, dtype=float) + 0.5)
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


class DepthRenderer:
    """Z-depth images of a fixed mesh from any number of pinhole poses."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        import open3d as o3d

        from skyplan.geometry.visibility import raycasting_scene

        self._o3c = o3d.core
        self.scene = raycasting_scene(vertices, triangles)

    def render(self, K: np.ndarray, world_T_cam: np.ndarray, width: int, height: int
               ) -> tuple[np.ndarray, np.ndarray]:
        """(z-depth (n, H, W) float32 with inf where nothing is hit, hit triangle ids)."""
        T = np.asarray(world_T_cam, float).reshape(-1, 4, 4)
        d_cam = pixel_directions(K, width, height).reshape(-1, 3).astype(np.float32)
        n, p = len(T), d_cam.shape[0]
        rays = np.empty((n, p, 6), np.float32)
        rays[..., :3] = T[:, None, :3, 3].astype(np.float32)
        rays[..., 3:] = d_cam[None] @ T[:, :3, :3].transpose(0, 2, 1).astype(np.float32)
        rays = rays.reshape(-1, 6)
        ans = self.scene.cast_rays(self._o3c.Tensor(rays))
        t = ans["t_hit"].numpy().reshape(len(T), height, width)  # in units of |d|, z_cam(d) = 1
        prim = ans["primitive_ids"].numpy().reshape(len(T), height, width)
        return t.astype(np.float32), prim

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance from each point (N, 3) to the mesh."""
        q = self._o3c.Tensor(np.asarray(points, np.float32).reshape(-1, 3))
        return self.scene.compute_distance(q).numpy().astype(float)

    def closest(self, points: np.ndarray) -> np.ndarray:
        """Closest mesh point of each point (N, 3)."""
        q = self._o3c.Tensor(np.asarray(points, np.float32).reshape(-1, 3))
        return self.scene.compute_closest_points(q)["points"].numpy().astype(float)
