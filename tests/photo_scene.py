"""Small textured test scenes and orbit routes for the capture/reconstruct/evaluate tests."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from skyplan.config import SkyplanConfig
from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint, write_routes
from skyplan.geometry.angles import angles_from_direction
from skyplan.workspace import Workspace, write_json

LABELS = ["ground", "facade", "roof"]


def _box(lo, hi) -> o3d.geometry.TriangleMesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
    m.translate(lo)
    return m


def scene_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground square (12 m) with an asymmetric pair of boxes; labels ground/facade/roof."""
    parts = [_box((-6, -6, -0.1), (6, 6, 0.0)), _box((-1.0, -0.8, 0.0), (1.0, 0.8, 1.2)),
             _box((0.3, 0.2, 1.2), (1.0, 0.8, 1.8)), _box((-1.9, 0.4, 0.0), (-1.3, 1.3, 0.6))]
    verts, tris, labels = [], [], []
    off = 0
    for k, m in enumerate(parts):
        v = np.asarray(m.vertices)
        t = np.asarray(m.triangles)
        m.compute_triangle_normals()
        n = np.asarray(m.triangle_normals)
        if k == 0:
            lab = np.zeros(len(t), np.int32)
        else:
            lab = np.where(n[:, 2] > 0.9, 2, 1).astype(np.int32)
        verts.append(v)
        tris.append(t + off)
        labels.append(lab)
        off += len(v)
    v = np.concatenate(verts)
    t = np.concatenate(tris).astype(np.int32)
    lab = np.concatenate(labels)
    keep = ~((lab == 0) & (np.asarray(v)[t].mean(axis=1)[:, 2] < -0.05))  # ground: top only
    return v, t[keep], lab[keep]


def install_test_scene(ws: Workspace, seed: int = 7) -> None:
    v, t, lab = scene_mesh()
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                     o3d.utility.Vector3iVector(t))
    ws.scene_dir.mkdir(parents=True, exist_ok=True)
    o3d.io.write_triangle_mesh(str(ws.gt_mesh), mesh)
    np.save(ws.gt_labels, lab)
    area = float(mesh.get_surface_area())
    write_json(ws.scene_info, {"name": "testboxes", "texture_seed": seed, "label_names": LABELS,
                               "bounds_min": v.min(0).tolist(), "bounds_max": v.max(0).tolist(),
                               "area_m2": area})


def orbit_routes(ws: Workspace, rings=((20, 4.5, 1.8), (16, 4.5, 3.4)),
                 target=(0.0, 0.0, 0.7), drones=("A", "B")) -> np.ndarray:
    """Write routes.json: rings of (count, radius, height) viewpoints looking at ``target``.

    Viewpoints alternate between two sorties of the drones; returns the positions in flight
    order."""
    pts = []
    for count, radius, height in rings:
        a = np.linspace(0, 2 * np.pi, count, endpoint=False)
        pts.append(np.stack([radius * np.cos(a), radius * np.sin(a), np.full(count, height)], 1))
    pts = np.concatenate(pts)
    d = np.asarray(target) - pts
    heading, pitch = angles_from_direction(d)
    wps = [Waypoint(position=tuple(p), viewpoint_id=i, yaw_deg=float(h), pitch_deg=float(q))
           for i, (p, h, q) in enumerate(zip(pts, heading, pitch, strict=True))]
    half = len(wps) // 2
    transit = Waypoint(position=(0.0, -9.0, 3.0), viewpoint_id=None, yaw_deg=0.0, pitch_deg=0.0)
    routes = Routes(drones=[
        DroneRoute(id=drones[0], airport=(0, -9, 0),
                   sorties=[Sortie([transit] + wps[:half // 2], 10, 10),
                            Sortie(wps[half // 2:half] + [transit], 10, 10)]),
        DroneRoute(id=drones[1], airport=(0, 9, 0), sorties=[Sortie(wps[half:], 10, 10)])])
    write_routes(ws.routes, routes)
    return np.concatenate([pts[:half], pts[half:]])


def small_config(width_px: int = 400) -> SkyplanConfig:
    cfg = SkyplanConfig()
    cfg.capture.scale = width_px / cfg.camera.width_px
    return cfg
