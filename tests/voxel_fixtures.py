"""Perfect-knowledge ``WS/voxels/`` built from a known mesh, in the formats `skyplan fuse` writes.

- ``surface.ply``: points sampled evenly by area on the mesh (about one per
  ``surface_spacing**2``), with the outward unit triangle normals; points on faces hidden
  inside another solid or under the ground (touching faces) are left out, as a scan would;
- ``mesh.ply``: the mesh itself (only the ``sample_mask`` triangles when given);
- ``occupancy.npz`` (:mod:`skyplan.formats.voxels`): occupied inside the closed solids, on
  the surface and below the ground plane; free elsewhere inside the grid; a one-voxel
  unknown border;
- ``manifests/fuse.json`` recording those outputs (so staleness checks work).

Meshes are given as closed *solids* (watertight, outward oriented) plus an optional ground
square. Helpers build the analytic shapes used by the viewpoint tests.
"""

from __future__ import annotations

import time

import numpy as np
import open3d as o3d

from skyplan.config import SkyplanConfig
from skyplan.formats.voxels import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    VoxelMap,
    esdf_from_state,
    write_voxel_map,
)
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.manifest import write_manifest
from skyplan.workspace import Workspace, atomic_path

Mesh = tuple[np.ndarray, np.ndarray]


# --- shapes --------------------------------------------------------------------------------
def box(lo, hi) -> Mesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
    return np.asarray(m.vertices) + lo, np.asarray(m.triangles, dtype=np.int32)


def cylinder(radius: float, height: float, center=(0.0, 0.0), n: int = 96) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution=n, split=1)
    v = np.asarray(m.vertices) + np.array([center[0], center[1], height / 2])
    return v, np.asarray(m.triangles, dtype=np.int32)


def ring(r_in: float, r_out: float, height: float, center=(0.0, 0.0), n: int = 96) -> Mesh:
    """A ring building around a circular courtyard (annulus extruded upwards)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    rings = []
    for r in (r_out, r_in):
        for z in (0.0, height):
            rings.append(np.stack([center[0] + r * c, center[1] + r * s, np.full(n, z)], 1))
    v = np.concatenate(rings)                      # 0: out-bottom 1: out-top 2: in-bot 3: in-top
    i = np.arange(n)
    j = (i + 1) % n
    ob, ot, ib, it = 0, n, 2 * n, 3 * n
    tris = []
    tris += [np.stack([ob + i, ob + j, ot + j], 1), np.stack([ob + i, ot + j, ot + i], 1)]
    tris += [np.stack([ib + i, it + j, ib + j], 1), np.stack([ib + i, it + i, it + j], 1)]
    tris += [np.stack([ot + i, ot + j, it + j], 1), np.stack([ot + i, it + j, it + i], 1)]
    tris += [np.stack([ob + i, ib + j, ob + j], 1), np.stack([ob + i, ib + i, ib + j], 1)]
    return v, np.concatenate(tris).astype(np.int32)


def ground(half: float, z: float = 0.0, center=(0.0, 0.0)) -> Mesh:
    cx, cy = center
    v = np.array([[cx - half, cy - half, z], [cx + half, cy - half, z],
                  [cx + half, cy + half, z], [cx - half, cy + half, z]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)


def merge(*meshes: Mesh) -> Mesh:
    vs, ts, off = [], [], 0
    for v, t in meshes:
        vs.append(v)
        ts.append(t + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(ts).astype(np.int32)


def _legacy(mesh: Mesh) -> o3d.geometry.TriangleMesh:
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh[0]),
                                  o3d.utility.Vector3iVector(mesh[1]))
    m.compute_vertex_normals()
    return m


def _scene(mesh: Mesh) -> o3d.t.geometry.RaycastingScene:
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(mesh[0].astype(np.float32)),
                     o3d.core.Tensor(mesh[1].astype(np.uint32)))
    return sc


# --- voxels ---------------------------------------------------------------------------------
def occupancy_from_solids(solids: list[Mesh], ground_z: float | None, lo, hi,
                          voxel: float) -> VoxelMap:
    """Three-state grid over [lo, hi]: occupied in/on solids and below ground, unknown border."""
    lo = np.asarray(lo, float)
    shape = np.maximum(np.ceil((np.asarray(hi, float) - lo) / voxel).astype(int), 3)
    origin = lo + 0.5 * voxel
    ii = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    c = (origin + ii * voxel).astype(np.float32)
    occ = np.zeros(len(c), bool)
    for s in solids:
        sc = _scene(s)
        occ |= sc.compute_occupancy(o3d.core.Tensor(c)).numpy() > 0
        occ |= sc.compute_distance(o3d.core.Tensor(c)).numpy() <= 0.5 * voxel
    if ground_z is not None:
        occ |= c[:, 2] <= ground_z + 0.5 * voxel
    state = np.where(occ, OCCUPIED, FREE).astype(np.uint8).reshape(tuple(shape))
    state[[0, -1], :, :] = UNKNOWN
    state[:, [0, -1], :] = UNKNOWN
    state[:, :, [0, -1]] = UNKNOWN
    return VoxelMap(state=state, esdf=esdf_from_state(state, voxel), origin=origin,
                    voxel_size=float(voxel))


def write_perfect_voxels(ws: Workspace, solids: list[Mesh], ground_half: float | None = None,
                         ground_center=(0.0, 0.0), cfg: SkyplanConfig | None = None,
                         surface_spacing: float | None = None, margin: float | None = None,
                         seed: int = 0, ground_z: float | None = None,
                         sample_mask: np.ndarray | None = None) -> Mesh:
    """Write ``WS/voxels/`` (surface, mesh, occupancy) and the fuse manifest; returns the mesh.

    ``ground_z``: below it is occupied (default: 0 with ``ground_half``, else none);
    ``sample_mask``: triangles of the merged mesh the surface cloud is drawn from (default
    all). The grid reaches ``margin`` (default: 1.5 x the GSD stand-off + 3 m, at most 25 m)
    beyond the mesh so stand-off cameras lie in known free space.
    """
    started = time.time()
    cfg = cfg or ws.load_config()
    parts = list(solids)
    gz = ground_z
    if ground_half is not None:
        parts.append(ground(ground_half, 0.0, ground_center))
        gz = 0.0
    mesh = merge(*parts)
    spacing = surface_spacing or cfg.planning.voxel_size_m
    area = 0.5 * np.linalg.norm(np.cross(mesh[0][mesh[1][:, 1]] - mesh[0][mesh[1][:, 0]],
                                         mesh[0][mesh[1][:, 2]] - mesh[0][mesh[1][:, 0]]),
                                axis=1).sum()
    tris = mesh[1] if sample_mask is None else mesh[1][np.asarray(sample_mask, bool)]
    pts, _, nrm, _ = sample_mesh_area(mesh[0], tris, int(area / spacing**2) + 1, seed)
    # a scan only sees exposed surface: drop points whose outside is inside another solid
    # (faces where solids touch each other or the ground)
    probe = (pts + 0.02 * nrm).astype(np.float32)
    hidden = probe[:, 2] < 0.0 if gz is not None else np.zeros(len(pts), bool)
    for s in solids:
        hidden |= _scene(s).compute_occupancy(o3d.core.Tensor(probe)).numpy() > 0
    pts, nrm = pts[~hidden], nrm[~hidden]
    if margin is None:
        margin = min(25.0, 1.5 * cfg.camera.distance_for_gsd(cfg.planning.gsd_m) + 3.0)
    lo = mesh[0].min(0) - margin
    hi = mesh[0].max(0) + margin
    lo[2] = min(lo[2], -2 * cfg.planning.occupancy_voxel_m)
    vm = occupancy_from_solids(solids, gz, lo, hi, cfg.planning.occupancy_voxel_m)
    ws.voxels_dir.mkdir(parents=True, exist_ok=True)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.normals = o3d.utility.Vector3dVector(nrm)
    with atomic_path(ws.surface) as tmp:
        o3d.io.write_point_cloud(str(tmp.with_suffix(".ply")), pcd)
        tmp.with_suffix(".ply").replace(tmp)
    seen = mesh if sample_mask is None else (mesh[0], tris)
    with atomic_path(ws.voxel_mesh) as tmp:
        o3d.io.write_triangle_mesh(str(tmp.with_suffix(".ply")), _legacy(seen))
        tmp.with_suffix(".ply").replace(tmp)
    write_voxel_map(ws.occupancy, vm)
    write_manifest(ws, "fuse", cfg, ("planning", "fuse"), [],
                      [ws.surface, ws.voxel_mesh, ws.occupancy], started)
    return mesh


def write_scene_voxels(ws: Workspace, name: str, cfg: SkyplanConfig | None = None) -> Mesh:
    """Perfect voxels of a built-in scene (``skyplan.scenes``), plus its ground truth."""
    from skyplan.scenes import get_scene, install_scene

    sc = get_scene(name)
    mesh = (np.asarray(sc.vertices, float), np.asarray(sc.triangles, np.int32))
    write_perfect_voxels(ws, [mesh], cfg=cfg, ground_z=0.0, sample_mask=sc.visible_mask())
    install_scene(ws, sc)
    return mesh


def write_gt(ws: Workspace, mesh: Mesh, labels: np.ndarray, label_names: list[str]) -> None:
    """Write a ground-truth mesh, labels and scene info (contract 1 layout) into ``WS/scene``."""
    import json

    ws.scene_dir.mkdir(parents=True, exist_ok=True)
    o3d.io.write_triangle_mesh(str(ws.gt_mesh), _legacy(mesh))
    np.save(ws.gt_labels, np.asarray(labels, np.int32))
    lo, hi = mesh[0].min(0), mesh[0].max(0)
    ws.scene_info.write_text(json.dumps({"name": "fixture", "texture_seed": 0,
                                         "label_names": label_names,
                                         "bounds_min": lo.tolist(), "bounds_max": hi.tolist(),
                                         "area_m2": 0.0}))
