# The README quick tour's settings in the test suite (tests/test_readme.py): the demo preset
# with smaller photos and fewer SIFT features, so the whole tour (two plans, photos,
# reconstruction, evaluation) runs in minutes. Scan, fuse and planning stay the demo's.
preset: demo
capture:
  scale: 0.05
reconstruct:
  max_num_features: 1536
