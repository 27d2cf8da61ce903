# The demo's settings: the default rig and camera, tuned so the whole chain runs in minutes
# on a 2-core machine: 1.5 mm GSD, coarser voxels, lower overlap, photos rendered at 1/16
# size (the field of view and the GSD-to-pixel relation stay exact), fewer SIFT features.
preset: default
planning:
  gsd_m: 0.0015
  voxel_size_m: 0.15
  overlap_front: 0.7
  overlap_side: 0.6
capture:
  scale: 0.0625
reconstruct:
  max_num_features: 2048
