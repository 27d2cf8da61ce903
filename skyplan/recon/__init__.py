"""Reconstruction algorithms behind `skyplan reconstruct`: image pairing from the plan,
COLMAP sparse stage (pose priors, sub-model merging), CPU dense stereo and meshing."""
