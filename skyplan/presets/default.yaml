# skyplan default settings: every key with its default value (the generic full-frame rig).
rig: null
seed: 0
camera:
  name: sony-a7r-iv-35mm
  width_px: 9504
  height_px: 6336
  focal_mm: 35.0
  sensor_width_mm: 35.7
  sensor_height_mm: 23.8
scanner:
  pairs: 4
  fisheye_fov_deg: 220.0
  baseline_m: 0.12
  fisheye_image_px: 2160
  face_resolution_px: 128
  min_range_m: 0.5
  best_range_m: 6.0
  max_range_m: 15.0
  disparity_sigma_px: 0.15
  dropout: 0.02
  depth: model
  stereo_match_px: null
  stereo_block_px: 5
drone:
  model: generic-quad
  endurance_s: 3000.0
  speed_mps: 5.0
  reserve_frac: 0.15
  max_altitude_m: 120.0
  min_altitude_m: 1.5
  safety_distance_m: 1.5
  takeoff_landing_s: 60.0
  capture_s: 2.0
  yaw_rate_dps: 60.0
  gimbal_rate_dps: 90.0
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 30.0
fleet:
  drones:
  - id: A
    airport:
    - -25.0
    - -25.0
    - 0.0
    endurance_s: null
    nominal_endurance_s: null
    speed_mps: null
  - id: B
    airport:
    - 25.0
    - -25.0
    - 0.0
    endurance_s: null
    nominal_endurance_s: null
    speed_mps: null
planning:
  gsd_m: 0.001
  gsd_max_factor: 1.5
  overlap_front: 0.8
  overlap_side: 0.7
  voxel_size_m: 0.1
  truncation_voxels: 4.0
  occupancy_voxel_m: 0.25
  min_views: 3
  incidence_max_deg: 60.0
  method: tangent
geo:
  lat_deg: 22.5431
  lon_deg: 114.0579
  height_m: 0.0
  height_ref: ellipsoid
scan:
  standoff_m: 4.0
  spacing_m: 3.0
  ring_step_m: 3.0
  low_pass_m: null
  outer_offset_m: 12.0
  outer_rings: 2
  overhead: true
  descend: true
  descent_clearance_m: 1.0
  clearance_margin_m: 0.3
  check_step_m: 0.1
  max_poses: 3000
explore:
  voxel_m: 0.5
  region_min_m: null
  region_max_m: null
  margin_m: 6.0
  ceiling_margin_m: 5.0
  sense_spacing_m: 3.0
  task_cell_m: 4.0
  min_task_voxels: 6
  surface_weight: 0.3
  view_distance_m: 3.0
  clearance_margin_m: 0.3
  max_visits: 1
  max_legs: 2000
fuse:
  block_resolution: 8
  block_count: 20000
  weighting: stereo
  noise_floor_voxels: 0.5
  min_incidence_weight: 0.1
  normal_window_px: 5
  weight_threshold: 0.05
  occupied_margin_voxels: 0.5
  carve_stride_px: 2
  carve_step_voxels: 0.5
  surface_margin_voxels: 1.0
  carve_sigma: 3.0
  surface_range_m: null
  no_return_carve_m: null
  zero_is_no_return: false
  no_return_erode_px: 2
  occupancy_weight_threshold: 1.0e-06
  border_voxels: 2
  max_grid_voxels: 300000000
viewpoints:
  max_distance_m: 30.0
  neighbor_radius_m: 1.0
  section_thickness_m: 0.0
  section_points: 24
  line_fit_neighbors: 6
  min_section_points: 5
  parallel_deg: 2.0
  straight_radius_factor: 25.0
  tangent_side_check: true
  repair_cone_deg:
  - 10.0
  - 20.0
  - 35.0
  - 50.0
  - 60.0
  repair_azimuths: 8
  repair_distance_factors:
  - 1.0
  - 0.8
  - 1.25
  - 0.6
  - 0.4
  offaxis_aim: true
  aim_frame_frac: 0.8
  altitude_clamp: true
  densify_factor: 0.3
  pool_cone_deg: 20.0
  pool_cone_views: 4
  pool_normal_views: 2
  cover_density: 2
  selection: reconstruct
  h_target: 3.5
  h_min_gain: 3.0
  coverage_weight: 10.0
  probe_views: 8
  pool_distance_factors:
  - 0.7
  centroid_radius_m: 0.0
  min_parallax_deg: 5.0
  occlusion_tol_m: 0.0
  coverage_samples: 20000
  reconstructability_dmax_factor: 0.0
  graph_min_shared_m2: 2.0
  graph_min_overlap: 0.2
  graph_min_view_m2: 4.0
  graph_density: 6
  graph_max_axis_deg: 45.0
  graph_max_baseline_ratio: 1.0
  graph_min_baseline_ratio: 0.02
  bridge_views: 1000
  bridge_rounds: 4
  bridge_anchors: 4
  bridge_max_steps: 6
  bridge_drop_covered: true
  bridge_min_spacing_m: 1.0
routing:
  drones: null
  endurance_scale: 2.4
  allocation: compact
  capacity_slack: 0.1
  compact_iters: 8
  rebalance_iters: 6
  mass_neighbours: 2
  estimate_lkh_max: 2000
  tsp_max_trials: 100
  tsp_runs: 1
  tsp_matrix_max: 2500
  lazy_iters: 8
  path_stride_voxels: 2
  path_max_nodes: 1000000
  check_step_m: 0.0
  takeoff_height_m: 6.0
  battery_swap_s: 120.0
export:
  formats:
  - dji-wpml
  - qgc-plan
  - mavlink-wpl
  - litchi-csv
  - kml
  - geojson
  height_mode: relative
  geoid_undulation_m: null
  speed_mps: null
  transitional_speed_mps: 5.0
  finish: auto
  takeoff_climb_m: 3.0
  airport_tolerance_m: 1.0
  rc_lost_action: goBack
  wpml_version: 1.0.6
  dji_drone_enum: 89
  dji_drone_sub_enum: 0
  dji_payload_enum: 65534
  dji_payload_position: 0
  dji_max_waypoints: 65535
  litchi_max_waypoints: 99
  mavlink_max_waypoints: 1000
  dji_min_spacing_m: 0.5
  litchi_min_spacing_m: 0.6
  mavlink_min_spacing_m: 0.0
  geofence_margin_m: 10.0
  mavlink_firmware: px4
capture:
  scale: 0.125
  jpeg_quality: 92
  supersample: 1
  sun_azimuth_deg: 135.0
  sun_elevation_deg: 50.0
  ambient: 0.35
  sky_rgb:
  - 0.62
  - 0.74
  - 0.9
  make: skyplan
  start_time_utc: '2026-01-01T10:00:00'
reconstruct:
  mapper: incremental
  matching: auto
  exhaustive_max_images: 60
  spatial_neighbors: 30
  pair_neighbors: 20
  pair_bridge_neighbors: 8
  pair_samples: 20000
  use_pose_priors: true
  prior_position_std_m: 1.0
  merge_models: true
  sequential_overlap: 10
  max_num_features: 0
  sift_first_octave: auto
  sift_upsample_max_px: 1000
  features_px: 300.0
  max_image_size: 1600
  ba_global_ignore_redundant_points: true
  camera_model: SIMPLE_RADIAL
  refine_intrinsics: true
  fixed_focal_spread_deg: 15.0
  num_threads: 2
  min_registered_frac: 0.5
  min_registered: 3
  georegister_max_error_m: 1.0
  dense: auto
  stereo:
    pairs: 2
    views: 6
    min_angle_deg: 3.0
    good_angle_deg: 10.0
    max_angle_deg: 35.0
    max_axis_angle_deg: 45.0
    max_image_size: 1000
    block_size: 5
    uniqueness_ratio: 10
    lr_max_diff_px: 1.0
    min_texture: 2.0
    depth_margin: 1.15
    max_disparities: 384
    consistency_rel: 0.01
    min_consistent: 2
    voxel_m: 0.0
    voxel_px: 2.0
    mesh_min_weight: 2.0
  geo_max_offset_km: 50.0
evaluate:
  model: auto
  voxel_m: 0.1
  threshold_m: 0.1
  gt_samples_per_voxel: 8.0
  max_gt_samples: 3000000
  icp_max_distance_m: 0.0
  icp_max_iterations: 50
  fpfh_radius_voxels: 5.0
  ransac_iterations: 100000
  histogram_bins: 50
  exclude_regions:
  - base
  histogram_max_m: 0.0
baseline:
  geometry: auto
  margin_m: 3.0
  grid_angle_deg: null
  ground_threshold_m: 0.3
  oblique_tilt_deg: 45.0
  double_grid_tilt_deg: 20.0
  orbit_radii_m: []
  orbit_heights_m: []
  orbit_angle_step_deg: 10.0
  orbit_target_height_m: null
blocks:
  raster_m: 1.0
  building_min_height_m: 2.0
  overlap_m: 15.0
  min_block_m: 30.0
  capture_drones: null
schedule:
  recon_s_per_photo: 2.0
  explorers: 1
  n_max: 8
  min_gain: 0.05
