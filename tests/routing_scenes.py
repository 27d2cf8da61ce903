"""Small synthetic voxel maps and viewpoint sets for the routing tests (numpy only)."""

from __future__ import annotations

import numpy as np

from skyplan.config import CameraConfig, SkyplanConfig, config_from_dict
from skyplan.formats.viewpoints import Viewpoint, ViewpointSet
from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN, VoxelMap, esdf_from_state


def box_map(lo=(-20.0, -20.0, -1.0), hi=(20.0, 20.0, 16.0), voxel=0.5,
            boxes=(), unknown_boxes=()) -> VoxelMap:
    """Free box with an unknown one-voxel border, occupied ground slab (z <= 0) and occupied
    axis-aligned ``boxes`` [(lo, hi), ...] (voxels whose centres lie inside)."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    shape = np.ceil((hi - lo) / voxel).astype(int) + 1
    origin = lo
    c = [origin[k] + np.arange(shape[k]) * voxel for k in range(3)]
    X, Y, Z = np.meshgrid(*c, indexing="ij")
    st = np.full(tuple(shape), FREE, np.uint8)
    st[Z <= 0.0] = OCCUPIED
    st[Z < -0.6] = UNKNOWN
    for blo, bhi in boxes:
        m = (X >= blo[0]) & (X <= bhi[0]) & (Y >= blo[1]) & (Y <= bhi[1]) & (Z >= blo[2]) & \
            (Z <= bhi[2])
        st[m] = OCCUPIED
    for blo, bhi in unknown_boxes:
        m = (X >= blo[0]) & (X <= bhi[0]) & (Y >= blo[1]) & (Y <= bhi[1]) & (Z >= blo[2]) & \
            (Z <= bhi[2])
        st[m] = UNKNOWN
    st[0, :, :] = st[-1, :, :] = UNKNOWN
    st[:, 0, :] = st[:, -1, :] = UNKNOWN
    st[:, :, -1] = UNKNOWN
    return VoxelMap(state=st, esdf=esdf_from_state(st, voxel), origin=origin, voxel_size=voxel)


def slab_map(*solids, shape=(100, 80, 20), voxel=0.5) -> VoxelMap:
    """Free air over a two-voxel occupied ground, occupied boxes (voxel index corners
    ``(lo, hi)``), unknown border (sides and top); origin at 0."""
    s = np.full(shape, FREE, np.uint8)
    s[:, :, :2] = OCCUPIED
    for lo, hi in solids:
        s[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = OCCUPIED
    s[[0, -1], :, :] = UNKNOWN
    s[:, [0, -1], :] = UNKNOWN
    s[:, :, -1] = UNKNOWN
    return VoxelMap(state=s, esdf=esdf_from_state(s, voxel), origin=np.zeros(3), voxel_size=voxel)


def viewpoint_set(points, yaw=None, pitch=None, ids=None) -> ViewpointSet:
    pts = np.asarray(points, float).reshape(-1, 3)
    n = len(pts)
    yaw = np.zeros(n) if yaw is None else np.broadcast_to(yaw, (n,))
    pitch = np.zeros(n) if pitch is None else np.broadcast_to(pitch, (n,))
    ids = list(range(n)) if ids is None else ids
    vps = [Viewpoint(id=int(ids[i]), position=tuple(pts[i]), yaw_deg=float(yaw[i]),
                     pitch_deg=float(pitch[i]), target=tuple(pts[i] + [0, 1, 0]),
                     distance_m=1.0, gsd_m=0.001) for i in range(n)]
    return ViewpointSet(camera=CameraConfig(), viewpoints=vps)


def config(fleet=None, **sections) -> SkyplanConfig:
    """Config with small-scene settings; ``fleet``: list of drone dicts."""
    data = {"drone": {"safety_distance_m": 1.0, "min_altitude_m": 1.5, "takeoff_landing_s": 30.0,
                      "capture_s": 1.0},
            "routing": {"rebalance_iters": 2, "compact_iters": 4, "tsp_max_trials": 50},
            "planning": {"occupancy_voxel_m": 0.5}}
    for k, v in sections.items():
        data.setdefault(k, {}).update(v)
    if fleet is not None:
        data["fleet"] = {"drones": fleet}
    return config_from_dict(data)
