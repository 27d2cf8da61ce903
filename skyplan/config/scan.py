"""Config of `skyplan scan`: the simulated exploration flight of the scanning ball."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class ScanConfig(Section):
    """Exploration path of the simulated scanning ball (rings, outer rings, overhead, descents)."""

    standoff_m: float = Field(
        4.0, gt=0, description="working distance: offset of the rings from the scene's footprint"
    )
    spacing_m: float = Field(3.0, gt=0, description="distance between scan poses along the path")
    ring_step_m: float = Field(3.0, gt=0, description="height step between rings and descents")
    low_pass_m: float | None = Field(
        None, gt=0,
        description="height of the lowest ring (sees under eaves); default: the lowest safe "
        "height, max(drone.min_altitude_m, drone.safety_distance_m + clearance_margin_m)",
    )
    outer_offset_m: float = Field(
        12.0, ge=0,
        description="offset of the outer rings, so free space that far from the surfaces is seen",
    )
    outer_rings: int = Field(2, ge=0, le=10, description="number of outer rings (0 = none)")
    overhead: bool = Field(True, description="fly a lawn-mower grid above the scene")
    descend: bool = Field(
        True, description="descend into open pits and courtyards from the overhead grid"
    )
    descent_spacing_m: float | None = Field(
        None, gt=0,
        description="least horizontal distance between two descents (greedy, in flight order); "
        "default (null): descend at every overhead node whose column is open",
    )
    descent_clearance_m: float = Field(
        1.0, ge=0, description="extra clearance beyond the safety distance kept while descending"
    )
    clearance_margin_m: float = Field(
        0.3, ge=0, description="poses are kept at least safety distance + this from the scene"
    )
    check_step_m: float = Field(
        0.1, gt=0, le=1, description="sampling step of the dense clearance check along the path"
    )
    max_poses: int = Field(
        3000, ge=10,
        description="cap on scan poses; on larger scenes spacing and ring step grow to fit",
    )
