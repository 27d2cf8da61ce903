"""Config of `skyplan baseline`: traditional flight patterns for comparison."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class BaselineConfig(Section):
    """Baseline pattern settings."""

    oblique_tilt_deg: float = Field(45.0, gt=0, lt=90, description="oblique camera tilt")
