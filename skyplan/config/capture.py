"""Config of `skyplan capture`: the simulated photo camera."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class CaptureConfig(Section):
    """Rendering settings of the simulated camera."""

    scale: float = Field(0.125, gt=0, le=1, description="render at this fraction of full size")
    jpeg_quality: int = Field(92, ge=50, le=100, description="JPEG quality")
