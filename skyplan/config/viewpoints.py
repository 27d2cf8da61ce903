"""Config of `skyplan viewpoints` and `skyplan coverage`."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from skyplan.config.base import Section


class ViewpointsConfig(Section):
    """Viewpoint generation settings (target GSD, overlaps, k, method live in `planning`)."""

    max_distance_m: float = Field(
        30.0, gt=0, description="farthest stand-off allowed (the GSD distance is clamped to it)"
    )
    neighbor_radius_m: float = Field(
        1.0, gt=0, description="radius r of the local section line T = neighbor(P, B, r) (eq. 1)"
    )
    section_thickness_m: float = Field(
        0.0, ge=0, description="thickness of a horizontal/vertical section slab; 0 = 2 x TSDF voxel"
    )
    section_points: int = Field(
        24, ge=4, le=128, description="at most this many section points form T (nearest to P)"
    )
    line_fit_neighbors: int = Field(
        6, ge=2, le=32, description="K neighbours of each T point in the line fit (eq. 3)"
    )
    min_section_points: int = Field(
        5, ge=3, description="fewer section points than this: degenerate (too few neighbours)"
    )
    parallel_deg: float = Field(
        2.0, gt=0, lt=45, description="normal pairs closer than this in angle do not intersect"
    )
    straight_radius_factor: float = Field(
        25.0, gt=1, description="circle radius above this x r: the section is a straight line"
    )
    tangent_side_check: bool = Field(
        True, description="flip a tangent-circle direction whose camera side is inside a solid "
        "(ray cast against the fused mesh hits a back face)"
    )
    repair_cone_deg: list[float] = Field(
        [10.0, 20.0, 35.0, 50.0, 60.0], description="cone angles tried when a pose is infeasible"
    )
    repair_azimuths: int = Field(8, ge=3, le=32, description="directions per repair cone")
    repair_distance_factors: list[float] = Field(
        [1.0, 0.8, 1.25, 0.6, 0.4],
        description="stand-off multiples tried in repairs (kept within [safety, GSD limit])"
    )
    offaxis_aim: bool = Field(
        True, description="a repair ray steeper than the gimbal allows keeps the camera on "
        "the ray and clamps only the camera axis (the target off the image centre); off: "
        "the ray itself is clamped (needed for undersides such as eaves)"
    )
    aim_frame_frac: float = Field(
        0.8, gt=0, le=1, description="an off-axis target must project within this fraction "
        "of the half image width/height"
    )
    altitude_clamp: bool = Field(
        True, description="shorten an upward repair ray so the camera stays one occupancy "
        "voxel above drone.min_altitude_m instead of rejecting it"
    )
    densify_factor: float = Field(
        0.3, gt=0, le=1, description="around samples without a feasible pose or with one "
        "closer than this x the stand-off, view targets are re-sampled at this x the spacing "
        "(1 = off)"
    )
    pool_cone_deg: float = Field(
        20.0, ge=0, lt=80, description="extra candidate views per sample, tilted by this angle"
    )
    pool_cone_views: int = Field(
        4, ge=0, le=12, description="extra candidates per sample (0 = only the best pose)"
    )
    pool_normal_views: int = Field(
        2, ge=0, le=2, description="extra candidates per sample with the ray swung by "
        "pool_cone_deg about the surface normal (same incidence; 0-2)"
    )
    cover_density: int = Field(
        4, ge=1, le=4, description="the selection covers points this many times denser than "
        "the view targets (spacing / this; 2, the earlier default, left facades, columns and "
        "small curved structure below 3 true views between its points)"
    )
    selection: Literal["reconstruct", "multicover", "paper", "none"] = Field(
        "reconstruct", description="reconstruct: greedy on k-cover + reconstructability h(s) "
        "(Smith et al. 2018) then a removal pass; multicover: minimal set with >= k views and "
        "a parallax fix; paper: §3.2 as written (one tangent-circle pose per sample at the "
        "overlap interval, A from the local structure, no repair, no pool, no selection); "
        "none: keep the whole pool"
    )
    targets: Literal["all", "structure"] = Field(
        "all", description="what the plan photographs: all = the whole fused surface; "
        "structure = all but the ground, told from the map (a terrain raster of the lowest "
        "up-facing fused points, see ground_*); the ground stays an obstacle and counts in "
        "the view graph (an object or building survey where the terrain is context)"
    )
    ground_cell_m: float = Field(
        1.0, gt=0, description="targets structure: the terrain raster's cell"
    )
    ground_step_m: float = Field(
        0.5, gt=0, description="targets structure: neighbouring terrain cells at most this "
        "far apart in height are one surface (a plinth or wall higher than this is structure)"
    )
    ground_height_m: float = Field(
        0.3, ge=0, description="targets structure: an up-facing point at most this above its "
        "cell's terrain height is ground"
    )
    centroid_radius_m: float = Field(
        0.0, ge=0, description="section centroid A over the points within this radius of P; "
        "0 = the whole slab (selection paper: the stand-off distance)"
    )
    h_target: float = Field(
        3.5, gt=0, description="reconstruct: h(s) wanted per sample (gains above it count 0)"
    )
    h_min_gain: float = Field(
        3.0, ge=0, description="reconstruct: stop adding views when the best one adds less "
        "than this to the sum over samples of min(h_target, h) + coverage_weight x min(c, k)"
    )
    coverage_weight: float = Field(
        10.0, ge=0, description="reconstruct: gain of one missing view of a k-cover (λ)"
    )
    incidence_margin_deg: float = Field(
        10.0, ge=0, lt=80, description="the planner aims for views within "
        "planning.incidence_max_deg minus this margin of the fused normals, so that they stay "
        "valid on the true surface (the fused normals' error: median 12°, p90 32° under thin "
        "eaves); coverage and evaluation count views at planning.incidence_max_deg"
    )
    probe_views: int = Field(
        8, ge=0, le=64, description="cover points seen by fewer than k pool views get up to "
        "this many candidates from a dense probe of valid poses (undersides; 0 = off)"
    )
    probe_margin_views: int = Field(
        0, ge=0, le=16, description="cover points seen by fewer than k pool views before "
        "the probe (undersides, arcades) ask for k + this many views where the pool allows: "
        "their only views sit at the incidence limit, where the fused normals' error decides "
        "which of them count on the true surface (3 lifts the demo's eave undersides from 34 "
        "% to 49 % of their ceiling for +19 % photos; default 0 until such a plan is shown to "
        "register in one model)"
    )
    pool_distance_factors: list[float] = Field(
        [0.7], description="extra candidate per sample on its base ray at these multiples of "
        "the base range: < 1 closer (raise h's distance term; kept >= safety distance), > 1 "
        "farther (a larger footprint: more views per point, so more pairs for h(s); kept "
        "within the GSD range limit)"
    )
    removal_tolerance: float = Field(
        0.0, ge=0, description="reconstruct: the removal pass also drops a view whose loss "
        "takes at most this much h(s), summed, from the cover points below removal_h_keep "
        "(the k-cover and every point at or above removal_h_keep keep theirs; views tried "
        "cheapest first); 0 = only views that take nothing (latest pick first)"
    )
    cover_margin_views: int = Field(
        0, ge=0, le=4, description="the selection asks each cover point for "
        "planning.min_views + this many views where the pool allows (reconstruct, "
        "multicover): a margin for views the true surface does not count (fused normals, "
        "sparse cover points); coverage still counts planning.min_views"
    )
    removal_h_keep: float = Field(
        0.0, ge=0, description="reconstruct: cover points at or above this h(s) keep it "
        "through the removal pass; 0 = h_target"
    )
    min_parallax_deg: float = Field(
        5.0, ge=0, lt=90, description="a sample's views must span at least this ray angle"
    )
    occlusion_tol_m: float = Field(
        0.0, ge=0, description="a ray hit this close before the target is not an occluder; "
        "0 = half a TSDF voxel"
    )
    coverage_samples: int = Field(
        20000, ge=100, le=5_000_000, description="area samples on a mesh in `skyplan coverage`"
    )
    reconstructability_dmax_factor: float = Field(
        0.0, ge=0, description="d_max of h(s) as a multiple of the stand-off; 0 = GSD limit range"
    )
    # view graph (skyplan.geometry.viewgraph): when SfM can match two photos
    graph_min_shared_m2: float = Field(
        2.0, ge=0, description="a view-graph link needs at least this much co-visible surface"
    )
    graph_min_overlap: float = Field(
        0.2, ge=0, le=1, description="... and this fraction of the samples the smaller view sees"
    )
    graph_min_view_m2: float = Field(
        4.0, ge=0, description="candidates seeing less surface than this (and than "
        "graph_min_shared_m2) at the link rule are dropped: nothing could link them (the "
        "margin covers the fused normals' error near the incidence limit)"
    )
    graph_density: int = Field(
        6, ge=1, le=16, description="the view graph counts shared surface on points this many "
        "times denser than the view targets (spacing / this)"
    )
    graph_max_axis_deg: float = Field(
        45.0, gt=0, le=180, description="... and optical axes at most this far apart"
    )
    graph_max_baseline_ratio: float = Field(
        1.0, gt=0, description="... and a baseline at most this x the mean range to the surface"
    )
    graph_min_baseline_ratio: float = Field(
        0.02, ge=0, description="... and at least this x the mean range (0 = any)"
    )
    # replanning as the map grows (docs/algorithms.md, "Incremental replanning")
    incremental: bool = Field(
        True, description="when WS/viewpoints.json was planned by this step, with these "
        "settings, from an earlier map: keep the views the map change did not touch and plan "
        "only the surface around the change (`skyplan viewpoints --full`: a full plan)"
    )
    change_tolerance_voxels: int = Field(
        1, ge=0, le=4, description="an occupied voxel counts as changed when no voxel of the "
        "other map within this many voxels is occupied (a surface shifted by fusion noise or "
        "a lattice offset is not a change)"
    )
    bridge_views: int = Field(
        1000, ge=0, description="at most this many views added to join the view graph into "
        "one component (pool candidates and generated bridge poses; 0 = off)"
    )
    bridge_rounds: int = Field(
        4, ge=0, le=16, description="rounds of generated bridge candidates for the components "
        "the pool's candidates cannot join (0 = pool candidates only)"
    )
    bridge_anchors: int = Field(
        4, ge=1, le=32, description="per component apart, bridge poses are interpolated "
        "towards this many nearest views of the largest component"
    )
    bridge_max_steps: int = Field(
        6, ge=1, le=32, description="at most this many interpolated poses per anchor pair"
    )
    bridge_drop_covered: bool = Field(
        True, description="after bridging (bridge_views > 0), drop a component still apart "
        "from the largest when every surface point it sees keeps >= planning.min_views views "
        "without it"
    )
    bridge_min_spacing_m: float = Field(
        1.0, ge=0, description="no bridge view within this distance of a planned view (mission "
        "formats merge waypoints closer than export.*_min_spacing_m, <= 0.6 m by default)"
    )
    target_bounds_xy: tuple[float, float, float, float] | None = Field(
        None, description="[xmin, ymin, xmax, ymax]: plan (and report coverage of) only the "
        "surface whose (x, y) lies in this half-open rectangle; the rest of the map is context "
        "(obstacles, occluders). `skyplan blocks` sets it to each block's footprint, so "
        "neighbouring blocks do not plan their overlap twice; null: the whole surface")

    @model_validator(mode="after")
    def _target_bounds(self) -> ViewpointsConfig:
        b = self.target_bounds_xy
        if b is not None and not (b[0] < b[2] and b[1] < b[3]):
            raise ValueError("viewpoints.target_bounds_xy must be [xmin, ymin, xmax, ymax] with "
                             "xmin < xmax and ymin < ymax")
        return self
