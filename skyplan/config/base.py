"""Base class for typed config sections: unknown keys are rejected, values are validated."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    """A config section. Field descriptions double as documentation and ``--help`` text."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)
