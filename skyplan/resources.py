"""Resource guards: what a step will need (frames, grid voxels, memory), checked before it starts.

A refusal is a :class:`~skyplan.errors.ResourceError` (exit 3) that says what was estimated,
the limit, and the way out: coarser settings, or splitting the site with `skyplan blocks`.
Estimates are lower bounds of what the step will allocate, so a guard never refuses work
that would have fitted.
"""

from __future__ import annotations

import os

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import ResourceError, SystemFault

BLOCKS = "or split the site into blocks with `skyplan blocks`"
# bytes per occupancy voxel while fusing: state + weak flags (uint8), carve counters (2 x int32),
# the ESDF (float32) and the Euclidean distance transform's float64 result and int32 indices
OCC_BYTES_PER_VOXEL = 1 + 1 + 8 + 4 + 8 + 12
TSDF_BYTES_PER_VOXEL = 8  # tsdf + weight, float32
MEMORY_FRACTION = 0.8  # of the memory available when the step starts


def available_memory() -> int:
    """Bytes of memory available now (MemAvailable; total physical memory as a fallback)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def grid_voxels(lo: np.ndarray, hi: np.ndarray, voxel: float, border: int = 0) -> int:
    """Voxels of an axis-aligned grid covering [lo, hi] plus ``border`` voxels each side."""
    n = np.ceil((np.asarray(hi, float) - np.asarray(lo, float)) / voxel).astype(np.int64) + 1
    return int(np.prod(np.maximum(n, 1) + 2 * border, dtype=np.float64))


def _gib(b: float) -> str:
    return f"{b / 2**30:.1f} GiB"


def check_grid(n_voxels: int, cfg: SkyplanConfig, what: str, where: str) -> None:
    """Refuse an occupancy grid over ``fuse.max_grid_voxels`` or over the available memory."""
    limit = cfg.fuse.max_grid_voxels
    vox = cfg.planning.occupancy_voxel_m
    if n_voxels > limit:
        coarser = vox * float(np.cbrt(n_voxels / limit)) * 1.05
        raise ResourceError(f"{what} needs an occupancy grid of at least {n_voxels:.3g} voxels "
                            f"at {vox:g} m, over fuse.max_grid_voxels ({limit:.3g})", where,
                            f"use planning.occupancy_voxel_m >= {coarser:.2f} {BLOCKS}")
    check_memory(n_voxels * OCC_BYTES_PER_VOXEL + tsdf_bytes(cfg), what, where)


def tsdf_bytes(cfg: SkyplanConfig) -> int:
    """Memory of the TSDF voxel-block grid fuse allocates (fixed by its block count)."""
    fu = cfg.fuse
    return int(fu.block_count) * int(fu.block_resolution) ** 3 * TSDF_BYTES_PER_VOXEL


def check_memory(need: float, what: str, where: str) -> None:
    have = available_memory()
    if need > MEMORY_FRACTION * have:
        raise ResourceError(f"{what} needs about {_gib(need)} of memory, {_gib(have)} is "
                            "available", where, "use coarser planning.occupancy_voxel_m / "
                            f"planning.voxel_size_m or a smaller fuse.block_count, {BLOCKS}")


def check_scan(cfg: SkyplanConfig, lo: np.ndarray, hi: np.ndarray, est_poses: float,
               where: str) -> None:
    """Before scanning: the frames are capped by ``scan.max_poses`` (the spacing grows to fit,
    as documented), so what is checked is the occupancy grid that fusing them needs — at least
    the object plus the scan's stand-off on every side — and its memory."""
    sc = cfg.scan
    pad = np.array([sc.standoff_m, sc.standoff_m, 0.0])
    top = np.array([0.0, 0.0, sc.standoff_m])
    lo = np.minimum(np.asarray(lo, float) - pad, [np.inf, np.inf, 0.0])
    hi = np.asarray(hi, float) + pad + top
    n = grid_voxels(lo, hi, cfg.planning.occupancy_voxel_m, cfg.fuse.border_voxels)
    frames = 6 * min(est_poses, sc.max_poses)
    ext = hi - lo
    check_grid(n, cfg, f"scanning the {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} m site "
               f"(~{frames:.0f} frames)", where)


def check_disk(folder, need: float, what: str) -> None:
    """Refuse (ENOSPC line, exit 5) when ``folder``'s disk has less than ``need`` bytes free.

    Used before writers that cannot report a full disk cleanly (Open3D's native writers abort
    the process when a write fails)."""
    import shutil

    free = shutil.disk_usage(folder).free
    if need > free:
        raise SystemFault(f"disk full: {what} needs about {need / 2**20:.0f} MiB, "
                          f"{free / 2**20:.0f} MiB free (nothing was written)", str(folder),
                          "free disk space (or use a workspace on another disk) and rerun")
