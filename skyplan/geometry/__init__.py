"""Geometry shared by every step: angle conventions, camera poses, occupancy queries."""
