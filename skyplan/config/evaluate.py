"""Config of `skyplan evaluate` (paper §5.2 protocol)."""

from __future__ import annotations

from pydantic import Field

from skyplan.config.base import Section


class EvaluateConfig(Section):
    """Evaluation against ground truth."""

    voxel_m: float = Field(0.1, gt=0, description="voxel filter size for both clouds")
    threshold_m: float = Field(0.1, gt=0, description="tau for accuracy/completeness/F-score")
