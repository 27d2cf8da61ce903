"""Config of `skyplan fuse`: TSDF integration and the planning occupancy grid."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class FuseConfig(Section):
    """TSDF integration settings (voxel size and truncation live in `planning`)."""

    block_resolution: int = Field(8, ge=4, le=32, description="voxels per block side")
