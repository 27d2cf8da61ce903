"""Config of `skyplan reconstruct` (COLMAP through pycolmap)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from skyplan.config.base import Section


class DenseConfig(Section):
    """CPU dense stereo (skyplan.recon.dense; every threshold in docs/algorithms.md)."""

    pairs: int = Field(2, ge=1, description="stereo partners per reference photo")
    views: int = Field(6, ge=1, description="consistency partners per reference photo")
    min_angle_deg: float = Field(3.0, gt=0, description="least triangulation angle of a pair")
    good_angle_deg: float = Field(
        10.0, gt=0, description="triangulation angle from which a pair scores fully")
    max_angle_deg: float = Field(35.0, gt=0, description="largest triangulation angle")
    max_axis_angle_deg: float = Field(
        45.0, gt=0, le=90, description="largest angle between the optical axes of a pair")
    max_image_size: int = Field(1000, ge=64, description="photos downscaled to this side")
    block_size: int = Field(5, ge=1, description="SGBM block size (odd)")
    uniqueness_ratio: int = Field(10, ge=0, description="SGBM uniqueness ratio (percent)")
    lr_max_diff_px: float = Field(1.0, ge=0, description="left-right check tolerance (px)")
    min_texture: float = Field(
        2.0, ge=0, description="least grey-level std in the block (8-bit levels)")
    depth_margin: float = Field(
        1.15, ge=1, description="sparse depth range widened by this factor on both sides")
    max_disparities: int = Field(384, ge=16, description="largest SGBM disparity range")
    consistency_rel: float = Field(
        0.01, gt=0, description="relative depth agreement of a consistent partner")
    min_consistent: int = Field(2, ge=0, description="least consistent partners per pixel")
    voxel_m: float = Field(
        0.0, ge=0, description="fusion and TSDF voxel (m); 0 = voxel_px pixel footprints")
    voxel_px: float = Field(
        2.0, gt=0, description="auto voxel in median pixel footprints of the dense photos")
    mesh_min_weight: float = Field(
        2.0, gt=0, description="TSDF weight (depth maps) a mesh vertex needs")


class ReconstructConfig(Section):
    """Structure-from-motion settings (turned into pycolmap options in one function)."""

    mapper: Literal["incremental", "global"] = Field("incremental", description="SfM mapper")
    matching: Literal["auto", "exhaustive", "viewgraph", "spatial", "sequential"] = Field(
        "auto", description="auto: exhaustive up to exhaustive_max_images, else viewgraph "
                            "(pairs that see the same surface; needs the plan's poses and the "
                            "fused mesh), else spatial when positions are known, else "
                            "sequential")
    exhaustive_max_images: int = Field(60, ge=2, description="largest set matched exhaustively")
    spatial_neighbors: int = Field(30, ge=2, description="spatial matching: neighbours per image")
    pair_neighbors: int = Field(
        20, ge=1, description="viewgraph matching: heaviest view-graph links per photo "
                             "(link rule: viewpoints.graph_*)")
    pair_bridge_neighbors: int = Field(
        8, ge=0, description="viewgraph matching: best partners in other view groups per photo")
    pair_samples: int = Field(
        20000, ge=100, description="viewgraph matching: surface samples of the co-visibility")
    use_pose_priors: bool = Field(
        True, description="position priors (poses.json / GPS) in the mapper's bundle adjustment")
    prior_position_std_m: float = Field(
        1.0, gt=0, description="standard deviation of the position priors (GNSS)")
    abs_pose_min_num_inliers: int = Field(
        15, ge=6, description="incremental mapper: 2D-3D inliers a photo needs to register "
                              "(COLMAP's default 30); with 15 the demo's rematched photos map "
                              "as one model of 280/281 instead of two (docs/algorithms.md)")
    abs_pose_min_inlier_ratio: float = Field(
        0.1, gt=0, le=1, description="incremental mapper: least inlier ratio of a photo's "
                                     "2D-3D matches to register (COLMAP's default 0.25)")
    merge_models: bool = Field(
        True, description="merge geo-registered sub-models into one (they share the frame)")
    rematch_neighbors: int = Field(
        10, ge=0, description="viewgraph matching: when the verified pairs of at least "
                              "rematch_min_inliers leave groups apart, each photo's co-visible "
                              "photos of other groups are matched again; 0 = off")
    rematch_min_inliers: int = Field(
        100, ge=15, description="a strong pair: COLMAP's incremental mapper starts a model "
                                "only from such a pair (init_min_num_inliers, 100) and its "
                                "models follow the components of these pairs")
    rematch_rounds: int = Field(
        2, ge=1, description="rematch rounds at most (each stops early at one group or "
                             "when it adds no strong pair)")
    rematch_guided: bool = Field(
        True, description="rematch with COLMAP's guided matching (features matched again "
                          "along the estimated two-view geometry)")
    rematch_max_axis_deg: float = Field(
        60.0, gt=0, le=90, description="rematch: largest angle between the optical axes")
    merge_min_shared_tracks: int = Field(
        30, ge=1, description="merged model: two former sub-models count as joined by "
                              "observations when this many 3D points are seen from both "
                              "(COLMAP's abs_pose_min_num_inliers: what registering one "
                              "image needs); reported in merge_connectivity")
    sequential_overlap: int = Field(10, ge=1, description="sequential matching: images ahead")
    max_num_features: int = Field(
        0, ge=0, description="SIFT features per image; 0 = sized to the photos: one per "
                             "features_px pixels (of the SfM-scale photo), 1024 to 4096")
    features_px: float = Field(
        300.0, gt=0, description="auto feature count: photo pixels per SIFT feature")
    sift_first_octave: int | Literal["auto"] = Field(
        "auto", description="SIFT's first octave: -1 doubles the photo first (COLMAP's "
                            "default; finds more features in small photos, ~4x slower), 0 "
                            "starts at the photo's own size; auto = -1 while the SfM-scale "
                            "photo's longer side is at most sift_upsample_max_px, else 0")
    sift_upsample_max_px: int = Field(
        1000, ge=0, description="auto first octave: photos (at the sparse scale) whose longer "
                                "side exceeds this start at octave 0 (their own pixels "
                                "give the feature count without the doubled pyramid)")
    max_image_size: int = Field(
        1600, description="downscale photos larger than this for the sparse stage (-1 = no "
                          "limit): poses need far fewer pixels than the dense stage")
    ba_global_ignore_redundant_points: bool = Field(
        True, description="incremental mapper: each global bundle adjustment first on the 3D "
                          "points that add image coverage, then the rest with the poses "
                          "fixed (COLMAP's ba_global_ignore_redundant_points3D)")
    camera_model: Literal["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"] = (
        Field("SIMPLE_RADIAL", description="COLMAP camera model"))
    refine_intrinsics: bool = Field(True, description="let bundle adjustment refine intrinsics")
    fixed_focal_spread_deg: float = Field(
        15.0, ge=0, le=180, description="keep the photos' known focal length fixed when every "
                                        "planned optical axis lies within this angle of their "
                                        "mean (a nadir block: focal length and depth are "
                                        "ambiguous); 0 = never")
    num_threads: int = Field(2, ge=1, description="COLMAP threads")
    min_registered_frac: float = Field(
        0.5, ge=0, le=1, description="fail when fewer of the images register")
    min_registered: int = Field(3, ge=2, description="fail when fewer images register")
    georegister_max_error_m: float = Field(
        1.0, gt=0, description="RANSAC inlier distance of the camera-centre Sim3 fit")
    prior_check: bool = Field(
        True, description="after geo-registration, deregister photos farther than the Sim3 "
                          "inlier distance from their known position and register every "
                          "photo outside the model again, gated by its planned pose "
                          "(skyplan.recon.priors)")
    prior_gate_deg: float = Field(
        10.0, gt=0, lt=90, description="prior check: a 2D-3D correspondence is kept when the "
                                       "3D point seen from the planned pose lies within this "
                                       "angle of the keypoint's ray")
    prior_rematch_neighbors: int = Field(
        10, ge=0, description="prior check (our own photos): each photo outside the model is "
                              "first matched again (guided) with its this many "
                              "most-overlapping co-visible photos in the model (axes within "
                              "rematch_max_axis_deg); 0 = off")
    prior_min_inliers: int = Field(
        0, ge=0, description="prior check: 2D-3D inliers a photo needs to register again "
                             "(0 = abs_pose_min_num_inliers); the gate and the centre check "
                             "against the known position are evidence the mapper lacks")
    prior_rounds: int = Field(
        8, ge=0, description="prior check: registration rounds at most (each triangulates "
                             "the new photos' matches; stops when a round adds none)")
    dense: Literal["auto", "cpu", "cuda", "off"] = Field(
        "auto", description="dense model: cuda = COLMAP patch-match (pycolmap with CUDA), "
                            "cpu = OpenCV semi-global stereo; auto = cuda when available")
    stereo: DenseConfig = Field(default_factory=DenseConfig, description="CPU dense stereo")
    geo_max_offset_km: float = Field(
        50.0, gt=0, description="user photos farther than this from geo origin use their own "
                                "mean GPS position as the local ENU origin")

    @field_validator("sift_first_octave")
    @classmethod
    def _octave(cls, v: int | str) -> int | str:
        if v != "auto" and not -1 <= int(v) <= 2:
            raise ValueError("sift_first_octave is auto or an integer from -1 to 2")
        return v
