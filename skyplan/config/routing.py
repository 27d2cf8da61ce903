"""Config of `skyplan assign`, `skyplan route` and `skyplan validate`."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class RoutingConfig(Section):
    """Allocation and tour settings."""

    endurance_scale: float = Field(2.4, ge=0, description="'scale' of the paper's eq. 10")
