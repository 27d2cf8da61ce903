"""Site-level settings: partition into blocks (paper §4.2) and the three-stage schedule (eq. 11)."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class BlocksConfig(Section):
    """How `skyplan blocks` cuts a site into blocks that each fit one flight (paper §4.2)."""

    raster_m: float = Field(1.0, gt=0, le=10, description="cell of the site's height raster "
                            "used to find buildings and streets")
    building_min_height_m: float = Field(
        2.0, gt=0, description="raster cells this far above the ground level are building")
    overlap_m: float = Field(
        15.0, ge=0, description="margin of scene kept around each block's footprint (context "
        "for the block's scan and obstacles for its flights; a cut building keeps this much)")
    min_block_m: float = Field(
        30.0, gt=0, description="never split a block narrower than this (flagged if it still "
        "does not fit one flight)")
    capture_drones: int | None = Field(
        None, ge=1, description="drones sharing one block's capture flight when sizing blocks; "
        "default: the fleet's size")


class ScheduleConfig(Section):
    """The three-stage pipeline timeline of `skyplan schedule` (paper §4, §5.3, eq. 11)."""

    recon_s_per_photo: float = Field(
        2.0, gt=0, description="reconstruction cost per photo (s); measured on the reconstruct "
        "step: 71.5 s for 36 photos (benchmarks/results/reconstruct.json)")
    explorers: int = Field(1, ge=1, le=8, description="drones flying stage 1 (exploration)")
    n_max: int = Field(8, ge=1, le=32, description="largest number of capture drones tried")
    min_gain: float = Field(
        0.05, ge=0, lt=1, description="auto N: the smallest N beyond which more drones shorten "
        "the total time by at most this fraction")
