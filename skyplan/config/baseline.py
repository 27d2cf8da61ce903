"""Config of `skyplan baseline`: traditional flight patterns for comparison.

The target GSD and the front/side overlaps are the shared ``planning`` values, so a baseline
and skyplan's plan aim at the same resolution and overlap.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from skyplan.config.base import Section


class BaselineConfig(Section):
    """Baseline pattern settings (lawnmower, double-grid, oblique, orbit)."""

    geometry: Literal["auto", "voxels", "gt"] = Field(
        "auto", description="scene geometry for footprint, heights and safety: the fused voxel "
        "map, the ground-truth mesh, or auto (voxel map when present, else ground truth)")
    margin_m: float = Field(
        3.0, ge=0, le=500, description="extra ground covered around the scene footprint by grids")
    grid_angle_deg: float | None = Field(
        None, ge=0, lt=360, description="heading of the grid flight lines; default: along the "
        "longer side of the footprint")
    ground_threshold_m: float = Field(
        0.3, gt=0, le=10, description="geometry higher than this above the ground is scene "
        "structure (footprint and roof height come from it)")
    oblique_tilt_deg: float = Field(
        45.0, gt=0, lt=90, description="off-nadir tilt of the four oblique routes (pitch = -90 + "
        "tilt; DJI smart oblique default 45)")
    double_grid_tilt_deg: float = Field(
        20.0, ge=0, lt=90, description="off-nadir camera tilt of the double grid (Pix4Dcapture's "
        "camera angle 70 deg = 20 deg off nadir), looking along the flight direction")
    orbit_radii_m: list[float] = Field(
        default_factory=list, description="orbit circle radii around the footprint centre; empty: "
        "one circle at footprint circumradius + GSD distance")
    orbit_heights_m: list[float] = Field(
        default_factory=list, description="orbit circle altitudes; empty: rings from the GSD "
        "distance's image height and the side overlap, up to the roof top")
    orbit_angle_step_deg: float = Field(
        10.0, gt=0, le=90, description="angle between consecutive images on an orbit (Pix4D "
        "circular mission)")
    orbit_target_height_m: float | None = Field(
        None, description="height of the point of interest the orbit camera looks at; default: "
        "each ring's own height clamped to the structure (horizontal views of the facade)")

    @field_validator("orbit_radii_m", "orbit_heights_m")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if any(not (x > 0) for x in v):
            raise ValueError("every value must be > 0")
        return v
