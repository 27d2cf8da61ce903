# City-survey settings: a mapping drone (the DJI Mavic 3 Enterprise rig, 20 MP 4/3 camera)
# at 15 mm GSD, which it reaches 56 m from the surface, and a map sized for that scale —
# 0.25 m TSDF voxels, a 0.5 m planning grid, an 8 m scan spacing and 64 px scanner cube faces
# (1.4 deg per pixel: 0.15 m at the 6 m best range) — where the default's 0.1 m / 0.25 m /
# 3 m / 128 px serve 1 mm inspection photos from a few metres. The scan descends from its
# overhead grid at most every 18 m (not at every open grid node: the streets' descents and
# climbs were 2/3 of a block's stage-1 flight). The stand-off cap (viewpoints.max_distance_m)
# admits the 56 m, and the scan's outer rings fly 30 m out so the free space those cameras
# need is observed (scanner range 15 m). For sites cut into blocks (`skyplan blocks`).
preset: default
rig: mavic3e
planning:
  gsd_m: 0.015
  voxel_size_m: 0.25
  occupancy_voxel_m: 0.5
viewpoints:
  max_distance_m: 60.0
  # the coverage report's area samples per surface: at 10 000 its fractions move within
  # their sampling error (±0.002) of 20 000's on a 2 ha block, at half the step's cost
  coverage_samples: 10000
scanner:
  face_resolution_px: 64
scan:
  spacing_m: 8.0
  ring_step_m: 8.0
  descent_spacing_m: 18.0
  outer_offset_m: 30.0
