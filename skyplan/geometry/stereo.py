"""Stereo depth error model of the scanning ball's binocular pairs.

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
