"""Routes on a built-in scene, checked against the ground-truth mesh (not the voxel map)."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN, VoxelMap, esdf_from_state
from skyplan.geometry.flight import resolve_fleet
from skyplan.geometry.safety import check_routes
from skyplan.scenes import get_scene
from skyplan.steps.assign import AllocationInput, allocate, viewpoint_masses
from skyplan.steps.route import DroneTask, plan_routes
from tests.routing_scenes import config

VOXEL = 0.5


def _voxelize(scene, voxel: float):
    """Occupancy from the mesh: voxels within half a voxel diagonal of the surface are
    occupied, inside solids unknown, the rest free; an unknown border."""
    mesh = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                                       o3d.core.Tensor(scene.triangles.astype(np.int32)))
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(mesh)
    lo = scene.vertices.min(axis=0) - [0, 0, 0]
    hi = scene.vertices.max(axis=0) + [0, 0, 10.0]
    shape = np.ceil((hi - lo) / voxel).astype(int) + 1
    idx = np.argwhere(np.ones(shape, bool))
    c = (lo + idx * voxel).astype(np.float32)
    sd = rc.compute_signed_distance(o3d.core.Tensor(c)).numpy().reshape(shape)
    st = np.where(sd < 0, UNKNOWN, FREE).astype(np.uint8)
    st[np.abs(sd) <= voxel * np.sqrt(3) / 2] = OCCUPIED
    st[0], st[-1], st[:, 0], st[:, -1], st[:, :, -1] = (UNKNOWN,) * 5
    vm = VoxelMap(state=st, esdf=esdf_from_state(st, voxel), origin=lo, voxel_size=voxel)
    return vm, rc


def test_pavilion_routes_clear_the_ground_truth_mesh():
    scene = get_scene("pavilion")
    vm, rc = _voxelize(scene, VOXEL)
    # airport A west of the building: its far-side sorties must go around or over it
    cfg = config(fleet=[{"id": "A", "airport": (-14.0, 0.0, 0.0)},
                        {"id": "B", "airport": (14.0, 12.0, 0.0)}],
                 drone={"safety_distance_m": 1.5, "endurance_s": 150.0},
                 routing={"capacity_slack": 0.0})
    # viewpoints on rings around the building, kept where the map says they are safe
    a = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    pts = np.concatenate([np.stack([r * np.cos(a), 0.8 * r * np.sin(a), np.full_like(a, z)], 1)
                          for r, z in ((9.5, 2.5), (10.0, 5.0), (5.0, 9.0))])
    pts = pts[vm.clearance(pts) >= 1.6]
    assert len(pts) > 40
    specs = resolve_fleet(cfg)
    yaw = np.degrees(np.arctan2(-pts[:, 0], -pts[:, 1])) % 360
    inp = AllocationInput(points=pts, yaw=yaw, pitch=np.full(len(pts), -10.0),
                          mass_s=viewpoint_masses(pts, cfg, 5.0), specs=specs)
    al = allocate(inp, cfg, VOXEL)
    tasks = [DroneTask(spec=s, points=pts[al.labels == u], yaw=yaw[al.labels == u],
                       pitch=np.full(int((al.labels == u).sum()), -10.0),
                       ids=np.nonzero(al.labels == u)[0].tolist()) for u, s in enumerate(specs)]
    routes = plan_routes(tasks, vm, cfg)
    assert check_routes(routes, vm, cfg, list(range(len(pts)))) == []
    worst = np.inf
    for d in routes.drones:
        for s in d.sorties:
            P = np.array([w.position for w in s.waypoints])
            for p, q in zip(P[:-1], P[1:], strict=True):
                if np.allclose(p[:2], q[:2]) and np.allclose(p[:2], d.airport[:2]):
                    continue  # take-off column (exempt from the ground only)
                t = np.linspace(0, 1, max(2, int(np.linalg.norm(q - p) / 0.05)))[:, None]
                x = (p + t * (q - p)).astype(np.float32)
                dist = rc.compute_distance(o3d.core.Tensor(x)).numpy()
                worst = min(worst, float(dist.min()))
    # the voxel map's clearance is conservative to within (sqrt(3) - 1) / 2 voxel of the mesh
    assert routes.meta["blocked_edges"] >= 1  # some legs had to go around the building
    assert worst >= cfg.drone.safety_distance_m - 0.37 * VOXEL, worst
