"""Config of `skyplan scan`: the simulated exploration flight of the scanning ball."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class ScanConfig(Section):
    """Exploration path of the simulated scanning ball."""

    standoff_m: float = Field(4.0, gt=0, description="distance of the path from the scene")
    spacing_m: float = Field(3.0, gt=0, description="distance between scan poses along the path")
