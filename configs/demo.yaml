# The demo's settings: the default rig and camera, tuned so the whole chain runs in minutes
# on a 2-core machine (coarser voxels, lower overlap, photos rendered at 1/8 size).
preset: default
planning:
  voxel_size_m: 0.15
  overlap_front: 0.7
  overlap_side: 0.6
capture:
  scale: 0.125
