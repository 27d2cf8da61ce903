"""Config of `skyplan reconstruct` (COLMAP through pycolmap)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from skyplan.config.base import Section


class ReconstructConfig(Section):
    """Structure-from-motion settings."""

    mapper: Literal["incremental", "global"] = Field("incremental", description="SfM mapper")
