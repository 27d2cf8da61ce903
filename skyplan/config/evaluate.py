"""Config of `skyplan evaluate` (paper §5.2 protocol)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from skyplan.config.base import Section


class EvaluateConfig(Section):
    """Evaluation against ground truth."""

    model: Literal["auto", "dense", "sparse"] = Field(
        "auto", description="which reconstruction to score: auto = sfm/dense.ply when "
                            "reconstruct wrote it, else the sparse sfm/points.ply")
    voxel_m: float = Field(0.1, gt=0, description="voxel filter size for both clouds")
    threshold_m: float = Field(0.1, gt=0, description="tau for accuracy/completeness/F-score")
    gt_samples_per_voxel: float = Field(
        8.0, gt=0, description="Monte Carlo density of the GT sampling, samples per voxel area")
    max_gt_samples: int = Field(3_000_000, ge=1000, description="cap on GT samples")
    icp_max_distance_m: float = Field(
        0.0, ge=0, description="ICP correspondence distance (0 = 3 x voxel_m)")
    icp_max_iterations: int = Field(50, ge=1, description="ICP iterations")
    fpfh_radius_voxels: float = Field(5.0, gt=0, description="FPFH radius in voxel sizes")
    ransac_iterations: int = Field(100_000, ge=1000, description="FPFH RANSAC iterations")
    histogram_bins: int = Field(50, ge=5, description="bins of the error histogram")
    exclude_regions: list[str] = Field(
        default_factory=lambda: ["base"],
        description="GT regions left out of the evaluation (surfaces no camera can see, e.g. "
                    "the underside of a slab)")
    histogram_max_m: float = Field(
        0.0, ge=0, description="upper edge of the histogram (0 = 5 x threshold_m)")
