"""Config of `skyplan reconstruct` (COLMAP through pycolmap)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from skyplan.config.base import Section


class ReconstructConfig(Section):
    """Structure-from-motion settings (turned into pycolmap options in one function)."""

    mapper: Literal["incremental", "global"] = Field("incremental", description="SfM mapper")
    matching: Literal["auto", "exhaustive", "spatial", "sequential"] = Field(
        "auto", description="auto: exhaustive up to exhaustive_max_images, else spatial when "
                            "positions are known, else sequential")
    exhaustive_max_images: int = Field(60, ge=2, description="largest set matched exhaustively")
    spatial_neighbors: int = Field(30, ge=2, description="spatial matching: neighbours per image")
    sequential_overlap: int = Field(10, ge=1, description="sequential matching: images ahead")
    max_num_features: int = Field(8192, ge=256, description="SIFT features per image")
    max_image_size: int = Field(
        -1, description="downscale images larger than this for features (-1 = no limit)")
    camera_model: Literal["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"] = (
        Field("SIMPLE_RADIAL", description="COLMAP camera model"))
    refine_intrinsics: bool = Field(True, description="let bundle adjustment refine intrinsics")
    num_threads: int = Field(2, ge=1, description="COLMAP threads")
    min_registered_frac: float = Field(
        0.5, ge=0, le=1, description="fail when fewer of the images register")
    min_registered: int = Field(3, ge=2, description="fail when fewer images register")
    georegister_max_error_m: float = Field(
        1.0, gt=0, description="RANSAC inlier distance of the camera-centre Sim3 fit")
    dense: Literal["auto", "off"] = Field(
        "auto", description="dense MVS (patch-match + fusion) when CUDA is available")
    geo_max_offset_km: float = Field(
        50.0, gt=0, description="user photos farther than this from geo origin use their own "
                                "mean GPS position as the local ENU origin")
