"""Config of `skyplan viewpoints` and `skyplan coverage`."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class ViewpointsConfig(Section):
    """Viewpoint generation settings (target GSD, overlaps, k live in `planning`)."""

    neighbor_radius_m: float = Field(1.0, gt=0, description="radius r of the local section line")
