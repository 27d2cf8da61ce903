"""One check shared by init, scan and fuse: is this scene small enough for one workspace?

A workspace's fuse builds one dense occupancy/ESDF grid over everything its scan saw (the
scanned structure, plus the scan's outer rings and stand-off, plus the depth range around
them). :func:`estimated_grid_voxels` predicts that grid from the bounds alone; when it exceeds
``fuse.max_grid_voxels`` the scene is a *site*, which `skyplan blocks` cuts into blocks.
"""

from __future__ import annotations

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError

BLOCKS_HINT = ("split the site into blocks with `skyplan blocks WS`, then run them with "
               "`skyplan run WS --blocks`")


def estimated_grid_voxels(lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig,
                          scanned: bool = False) -> float:
    """Voxels of the occupancy grid fuse would build for structure (or scan poses) in [lo, hi].

    ``scanned``: ``lo, hi`` bound the scan poses already (fuse); otherwise they bound the
    structure and the scan's outer rings and stand-off are added (init, scan).
    """
    reach = cfg.scanner.max_range_m
    if not scanned:
        reach += cfg.scan.outer_offset_m + cfg.scan.standoff_m
    ext = np.asarray(hi, float) - np.asarray(lo, float)
    ext = ext + np.array([2 * reach, 2 * reach, reach])
    return float(np.prod(np.maximum(ext, 0.0) / cfg.planning.occupancy_voxel_m))


def too_big(lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig, scanned: bool = False) -> bool:
    return estimated_grid_voxels(lo, hi, cfg, scanned) > cfg.fuse.max_grid_voxels


def check_one_workspace(lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig, where: str,
                        scanned: bool = False) -> None:
    """Refuse (InputError) a scene too big for one workspace, pointing to `skyplan blocks`."""
    n = estimated_grid_voxels(lo, hi, cfg, scanned)
    if n > cfg.fuse.max_grid_voxels:
        ext = np.asarray(hi, float) - np.asarray(lo, float)
        raise InputError(
            f"{ext[0]:.0f} m x {ext[1]:.0f} m is a site too big for one workspace (its map "
            f"would need ~{n:.3g} voxels, over fuse.max_grid_voxels {cfg.fuse.max_grid_voxels})",
            where, BLOCKS_HINT)
