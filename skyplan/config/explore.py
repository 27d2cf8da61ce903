"""Config of `skyplan explore`: frontier exploration of an unknown scene by the fleet."""

from __future__ import annotations

from pydantic import Field, model_validator

from skyplan.config.base import Section


class ExploreConfig(Section):
    """Online exploration: map resolution, the block to explore, view tasks and stopping."""

    voxel_m: float = Field(
        0.5, gt=0, le=5, description="voxel size of the exploration map (free / occupied / "
        "unknown) the drones plan in while they fly",
    )
    region_min_m: tuple[float, float, float] | None = Field(
        None, description="lower corner of the block to explore (local ENU m); default: the "
        "footprint the survey covers (the scene's object box) minus margin_m, from the ground",
    )
    region_max_m: tuple[float, float, float] | None = Field(
        None, description="upper corner of the block to explore; default: the object box plus "
        "margin_m, up to its top plus ceiling_margin_m (the block's height limit)",
    )
    margin_m: float = Field(
        6.0, ge=0, description="default block: horizontal margin around the footprint"
    )
    ceiling_margin_m: float = Field(
        5.0, ge=0, description="default block: height above the tallest structure"
    )
    sense_spacing_m: float = Field(
        3.0, gt=0, description="the scanning ball takes a spherical depth frame every this many "
        "metres along its flight (and at every task)",
    )
    task_cell_m: float = Field(
        4.0, gt=0, description="frontier and under-observed voxels are grouped into view tasks "
        "on cells of this size",
    )
    min_task_voxels: int = Field(
        6, ge=1, description="a cell needs this many frontier / under-observed voxels to be a task"
    )
    surface_weight: float = Field(
        0.3, gt=0, description="an occupied voxel is well observed once its quality-weighted "
        "observed area (sum over pixels of TSDF weight x pixel footprint / voxel face) reaches "
        "this; below it the surface is under-observed and gets a view task",
    )
    view_distance_m: float = Field(
        3.0, gt=0, description="an under-observed surface task is viewed from this distance "
        "along its observed side",
    )
    clearance_margin_m: float = Field(
        0.3, ge=0, description="task view points keep safety distance + this from occupied "
        "and unknown space",
    )
    max_visits: int = Field(
        1, ge=1, description="a task cell that stays open after this many visits is given up "
        "(an unobservable frontier)",
    )
    max_legs: int = Field(2000, ge=1, description="cap on flight legs of the whole fleet")

    @model_validator(mode="after")
    def _region(self) -> ExploreConfig:
        if (self.region_min_m is None) != (self.region_max_m is None):
            raise ValueError("give both region_min_m and region_max_m, or neither")
        if self.region_min_m is not None and not all(
                a < b for a, b in zip(self.region_min_m, self.region_max_m, strict=True)):
            raise ValueError("region_min_m must be below region_max_m on every axis")
        return self
