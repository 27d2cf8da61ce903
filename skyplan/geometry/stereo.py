"""Stereo depth error model of the scanning ball's binocular pairs.

``depth: model`` (:func:`simulate`) perturbs the true depth with this model;
``depth: stereo`` (:class:`StereoMatcher`) renders each pair and matches it instead.

A pair with focal length f (pixels) and baseline b measures disparity d = f b / z. A matching
error of sigma_d pixels gives, to first order, a depth error sigma_z = z^2 / (f b) * sigma_d:
the error grows with the square of the distance, which is why the best range ends at ~6 m.
"""

from __future__ import annotations

import numpy as np

from skyplan.config.core import ScannerConfig


def depth_sigma(z: np.ndarray, scanner: ScannerConfig) -> np.ndarray:
    """Standard deviation of measured z-depth at true depth ``z`` (metres)."""
    z = np.asarray(z, float)
    return z * z / (scanner.stereo_focal_px * scanner.baseline_m) * scanner.disparity_sigma_px


def simulate(z_true: np.ndarray, scanner: ScannerConfig, rng: np.random.Generator
             ) -> tuple[np.ndarray, np.ndarray]:
    """Measured depth from true z-depth (inf = nothing hit) -> (depth with 0 = none, no_return).

    - true depth below ``min_range_m``: no measurement (0);
    - nothing hit, or true depth beyond ``max_range_m``: no return (free up to max range);
    - otherwise z + N(0, sigma_z); a result beyond ``max_range_m`` is dropped (0);
    - a random ``dropout`` fraction of all pixels gives nothing (0).
    """
    z = np.asarray(z_true, np.float64)
    finite = np.isfinite(z)
    no_return = ~finite | (z > scanner.max_range_m)
    valid = finite & (z >= scanner.min_range_m) & ~no_return
    zv = np.where(valid, z, 0.0)
    meas = zv + rng.standard_normal(z.shape) * depth_sigma(zv, scanner)
    valid &= (meas > 0) & (meas <= scanner.max_range_m)
    keep = rng.random(z.shape) >= scanner.dropout
    depth = np.where(valid & keep, meas, 0.0).astype(np.float32)
    return depth, no_return & keep


def match_factor(scanner: ScannerConfig) -> int:
    """Matching pixels per depth-face pixel (each axis): the pair is rendered at
    ``face_resolution_px`` times this, about ``stereo_match_px`` (default 2 f, so a 90-degree
    face is matched at the physical cameras' focal length)."""
    want = scanner.stereo_match_px or 2.0 * scanner.stereo_focal_px
    return max(1, int(round(want / scanner.face_resolution_px)))


class StereoMatcher:
    """The rig's binocular pairs, rendered textured and matched (``scanner.depth: stereo``).

    Per cube face a rectified pair is rendered: the left camera is the face, the right one the
    same orientation moved ``baseline_m`` along the face's x axis, both with the face's 90-degree
    field of view at ``match_factor`` times its resolution. OpenCV's semi-global block matching
    (``StereoSGBM``, 3-way, sub-pixel) with its left-right consistency check
    (``disp12MaxDiff`` = 1 px), uniqueness and speckle filters gives disparity d, depth
    z = f b / d; depths outside [min_range_m, max_range_m] are dropped. Each depth-face pixel
    takes the median of the valid matched depths of its block (none when fewer than half
    matched). No-return pixels (the ray met no surface within range: sky) are the depth
    renderer's, as in the noise model.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, texture_seed: int,
                 scanner: ScannerConfig):
        import cv2

        from skyplan.geometry.pinhole import Pinhole
        from skyplan.geometry.render import Renderer

        self.cv2 = cv2
        self.scanner = scanner
        self.k = match_factor(scanner)
        n = scanner.face_resolution_px * self.k
        self.f = n / 2.0
        cam = Pinhole(width=n, height=n, fx=self.f, fy=self.f, cx=n / 2.0, cy=n / 2.0,
                      sensor_width_mm=36.0, focal_mm=18.0)
        self.renderer = Renderer(vertices, triangles, texture_seed, cam)
        bs = scanner.stereo_block_px | 1
        max_d = self.f * scanner.baseline_m / scanner.min_range_m
        self.n_disp = int(16 * np.ceil(max_d / 16.0))
        self.sgbm = cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=self.n_disp, blockSize=bs, P1=8 * bs * bs,
            P2=32 * bs * bs, disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100,
            speckleRange=2, preFilterCap=63, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)

    def face_depth(self, world_T_cam: np.ndarray) -> np.ndarray:
        """Matched z-depth (n, n) at the matching resolution (0 = no match) of one face."""
        cv2 = self.cv2
        T_r = np.array(world_T_cam, float, copy=True)
        T_r[:3, 3] += T_r[:3, 0] * self.scanner.baseline_m  # camera x axis: to the right
        left = cv2.cvtColor(self.renderer.render(world_T_cam), cv2.COLOR_RGB2GRAY)
        right = cv2.cvtColor(self.renderer.render(T_r), cv2.COLOR_RGB2GRAY)
        disp = self.sgbm.compute(left, right).astype(np.float32) / np.float32(16.0)
        sc = self.scanner
        with np.errstate(divide="ignore"):
            z = np.where(disp > 0, np.float32(self.f * sc.baseline_m) / disp, np.float32(0.0))
        ok = (z >= sc.min_range_m) & (z <= sc.max_range_m)
        return np.where(ok, z, np.float32(0.0)).astype(np.float32)

    def measure(self, world_T_cam: np.ndarray, z_true: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(depth (m, r, r) with 0 = none, no-return mask) for the faces ``world_T_cam``
        (m, 4, 4); ``z_true`` (m, r, r) is the ray-cast depth, used for no-returns only."""
        k = self.k
        r = z_true.shape[-1]
        out = np.zeros(z_true.shape, np.float32)
        for i, T in enumerate(np.asarray(world_T_cam, float).reshape(-1, 4, 4)):
            z = self.face_depth(T).reshape(r, k, r, k).transpose(0, 2, 1, 3).reshape(r, r, k * k)
            valid = z > 0
            zs = np.where(valid, z, np.nan)
            enough = valid.sum(axis=2) * 2 >= k * k
            med = np.zeros((r, r), np.float32)
            if enough.any():
                med[enough] = np.nanmedian(zs[enough], axis=1)
            out[i] = med
        zt = np.asarray(z_true, np.float64)
        no_return = ~np.isfinite(zt) | (zt > self.scanner.max_range_m)
        out[no_return] = 0.0
        return out, no_return


def depth_sensor(scene, scanner: ScannerConfig):
    """``measure(world_T_cam, z_true, rng) -> (depth, no_return)`` of the configured kind."""
    if scanner.depth == "stereo":
        matcher = StereoMatcher(scene.vertices, scene.triangles, scene.texture_seed, scanner)
        return lambda T, z, rng: matcher.measure(T, z)
    return lambda T, z, rng: simulate(z, scanner, rng)
