# The README quick tour's settings in the test suite (tests/test_readme.py): the demo preset
# with a coarser scanner (64 px depth faces), 2.5 mm GSD (fewer photos) and smaller photos, so
# the whole tour (two plans, photos, reconstruction, evaluation) runs in minutes.
preset: demo
scanner:
  face_resolution_px: 64
planning:
  gsd_m: 0.0025
capture:
  scale: 0.05
reconstruct:
  max_num_features: 1024
  spatial_neighbors: 8
