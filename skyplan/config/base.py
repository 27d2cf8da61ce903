"""Base class for typed config sections: unknown keys are rejected, values are validated
(NaN and infinity are refused everywhere: a NaN airport or speed is a typo, never a setting)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    """A config section. Field descriptions double as documentation and ``--help`` text."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False,
                              allow_inf_nan=False)
