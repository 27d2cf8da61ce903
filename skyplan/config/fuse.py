"""Config of `skyplan fuse`: TSDF integration and the planning occupancy grid."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from skyplan.config.base import Section


class FuseConfig(Section):
    """TSDF integration and occupancy settings (voxel sizes and truncation live in `planning`)."""

    block_resolution: int = Field(8, ge=4, le=32, description="TSDF voxels per block side")
    block_count: int = Field(
        20000, ge=100, description="initial TSDF block capacity (the hash map grows as needed)"
    )
    weighting: Literal["stereo", "unit"] = Field(
        "stereo",
        description="TSDF observation weights: 'stereo' = inverse stereo depth variance x "
        "incidence cosine (paper 3.1); 'unit' = Open3D's plain running average",
    )
    noise_floor_voxels: float = Field(
        0.5, gt=0, description="depth noise floor (TSDF voxels) added to the stereo noise "
        "sigma_z = z^2 sigma_d / (f b); a pixel at the floor gets weight 1",
    )
    min_incidence_weight: float = Field(
        0.1, gt=0, le=1, description="lowest incidence factor (cosine) a grazing pixel keeps"
    )
    normal_window_px: int = Field(
        5, ge=1, le=31, description="box window (pixels) smoothing depth before the "
        "finite-difference normals that give the incidence angle",
    )
    weight_threshold: float = Field(
        0.05, ge=0, description="minimum accumulated weight of a TSDF voxel for the surface "
        "and mesh extraction",
    )
    occupied_margin_voxels: float = Field(
        0.5, ge=0, description="a planning voxel is occupied when a fused surface sample comes "
        "within this many TSDF voxels of it (the fused surface's error; capped below half a "
        "planning voxel)",
    )
    carve_stride_px: int = Field(
        2, ge=1, le=16, description="every n-th pixel (both axes) casts a carving ray"
    )
    carve_step_voxels: float = Field(
        0.5, gt=0, le=2, description="sample spacing along carving rays, in occupancy voxels"
    )
    surface_margin_voxels: float = Field(
        1.0, ge=0, description="carving stops where a ray sample comes this many occupancy "
        "voxels from the hit's tangent plane (margin / cos(incidence) along the ray)",
    )
    carve_sigma: float = Field(
        3.0, ge=0, description="carving also stops this many stereo sigma_z before the hit"
    )
    surface_range_m: float | None = Field(
        None, gt=0, description="depths up to this range are fused into the TSDF surface; "
        "farther ones (up to the depth limit) only carve the free space before them and block "
        "carving as weak obstacles; default (null): the depth limit. The paper's best sensing "
        "range is scanner.best_range_m (6 m; see docs/algorithms.md for the measured choice)",
    )
    no_return_carve_m: float | None = Field(
        None, ge=0, description="no-return pixels (and returns beyond range) carve free space "
        "up to this range; default (null): the depth limit, min(scanner.max_range_m, the "
        "scan's max_depth_m); 0 disables",
    )
    zero_is_no_return: bool = Field(
        False, description="for scans that do not mark no-return pixels (no no_return_value, "
        "e.g. imported), treat 0-depth pixels as no-return; off: 0 = no information",
    )
    no_return_erode_px: int = Field(
        2, ge=0, le=16, description="with zero_is_no_return, a 0 pixel carves only when every "
        "pixel within this many pixels is 0 too (isolated dropouts do not carve)",
    )
    occupancy_weight_threshold: float = Field(
        1e-6, ge=0, description="surface with at least this TSDF weight (but below "
        "weight_threshold) stops carving and keeps its voxels unknown: a weak obstacle",
    )
    border_voxels: int = Field(
        2, ge=1, le=50, description="unknown border around everything observed, in voxels"
    )
    max_grid_voxels: int = Field(
        300_000_000, ge=1000, description="refuse occupancy grids larger than this"
    )
