"""The part of the surface a plan is for (``viewpoints.target_bounds_xy``): a block's footprint
within its workspace, whose margin is context only."""

from __future__ import annotations

import numpy as np

from skyplan.config import SkyplanConfig


def in_target(points: np.ndarray, cfg: SkyplanConfig) -> np.ndarray | None:
    """Mask of the points (n, >=2) whose (x, y) lies in the target rectangle (half-open, as
    `blocks.json` footprints own points); None when the whole surface is the target."""
    b = cfg.viewpoints.target_bounds_xy
    if b is None:
        return None
    xy = np.asarray(points, float)[:, :2]
    return (xy[:, 0] >= b[0]) & (xy[:, 0] < b[2]) & (xy[:, 1] >= b[1]) & (xy[:, 1] < b[3])
