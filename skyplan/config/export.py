"""Config of `skyplan export-missions`."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class ExportConfig(Section):
    """Mission export settings."""

    wpml_version: str = Field("1.0.6", pattern=r"^1\.0\.\d+$", description="DJI WPML version")
