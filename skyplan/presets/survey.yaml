# City-survey settings: 15 mm GSD photos (the planner's stand-off is clamped to
# viewpoints.max_distance_m, 30 m) and a map sized for that scale — 0.25 m TSDF voxels, a
# 0.5 m planning grid, a 6 m scan spacing and 64 px scanner cube faces (1.4 deg per pixel:
# 0.15 m at the 6 m best range) — where the default's 0.1 m / 0.25 m / 3 m / 128 px serve
# 1 mm inspection photos from a few metres. For sites cut into blocks (`skyplan blocks`).
preset: default
planning:
  gsd_m: 0.015
  voxel_size_m: 0.25
  occupancy_voxel_m: 0.5
scanner:
  face_resolution_px: 64
scan:
  spacing_m: 6.0
  ring_step_m: 6.0
