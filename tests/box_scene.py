"""A simple box building with overhanging eaves on a ground square, written as a workspace's
ground truth (``scene/gt_mesh.ply``, ``gt_labels.npy``, ``scene.json``) — test fixture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

LABELS = ["ground", "roof", "facade", "eave_underside", "column"]


def _box(lo, hi):
    import open3d as o3d

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
    v = np.asarray(b.vertices) + lo
    return v, np.asarray(b.triangles)


def box_building(size=(8.0, 6.0), wall_h=3.0, eave=1.2, roof_t=0.4, ground_half=20.0):
    """Vertices, triangles, labels of the building (centred at the origin)."""
    sx, sy = size
    parts = [(*_box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, wall_h)), "walls"),
             (*_box((-sx / 2 - eave, -sy / 2 - eave, wall_h),
                    (sx / 2 + eave, sy / 2 + eave, wall_h + roof_t)), "roof")]
    g = ground_half
    gv = np.array([[-g, -g, 0], [g, -g, 0], [g, g, 0], [-g, g, 0]], float)
    gt = np.array([[0, 1, 2], [0, 2, 3]])
    verts, tris, labels = [gv], [gt], [np.zeros(2, np.int32)]
    off = len(gv)
    for v, t, kind in parts:
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        nz = n[:, 2] / np.linalg.norm(n, axis=1)
        if kind == "walls":  # side faces only (top is inside the roof slab, bottom on the ground)
            t = t[np.abs(nz) < 0.5]
            lab = np.full(len(t), 2)
        else:
            lab = np.where(nz > 0.5, 1, np.where(nz < -0.5, 3, 1))
        verts.append(v)
        tris.append(t + off)
        labels.append(lab.astype(np.int32))
        off += len(v)
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(labels)


def write_box_scene(root: str | Path, **kw) -> None:
    """Install the box building as the workspace's ground truth (skyplan.scenes format)."""
    from skyplan.scenes import Scene, install_scene
    from skyplan.workspace import Workspace

    v, t, lab = box_building(**kw)
    install_scene(Workspace(root), Scene(name="box", vertices=v, triangles=t.astype(np.int32),
                                         labels=lab, label_names=list(LABELS), source="test"))


def box_voxels(voxel: float = 0.5, half: float = 20.0, top: float = 12.0, **kw):
    """Perfect-knowledge occupancy of the box building: occupied inside/on the solids and the
    ground, free elsewhere, unknown one-voxel border (as the fuse contract)."""
    from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN, VoxelMap, esdf_from_state

    sx, sy = kw.get("size", (8.0, 6.0))
    wall_h, eave, roof_t = kw.get("wall_h", 3.0), kw.get("eave", 1.2), kw.get("roof_t", 0.4)
    origin = np.array([-half, -half, -1.0])
    n = np.rint((np.array([half, half, top]) - origin) / voxel).astype(int) + 1
    c = [origin[k] + np.arange(n[k]) * voxel for k in range(3)]
    X, Y, Z = np.meshgrid(*c, indexing="ij")
    h = 0.5 * voxel

    def inside(lo, hi):
        return ((X >= lo[0] - h) & (X <= hi[0] + h) & (Y >= lo[1] - h) & (Y <= hi[1] + h)
                & (Z >= lo[2] - h) & (Z <= hi[2] + h))

    occ = (Z <= h) | inside((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, wall_h)) | inside(
        (-sx / 2 - eave, -sy / 2 - eave, wall_h), (sx / 2 + eave, sy / 2 + eave, wall_h + roof_t))
    state = np.where(occ, OCCUPIED, FREE).astype(np.uint8)
    state[Z < -h] = UNKNOWN  # below the ground: never observed
    for ax in range(3):
        sl = [slice(None)] * 3
        sl[ax] = 0
        state[tuple(sl)] = UNKNOWN
        sl[ax] = -1
        state[tuple(sl)] = UNKNOWN
    return VoxelMap(state=state, esdf=esdf_from_state(state, voxel), origin=origin,
                    voxel_size=voxel)


def write_box_voxels(root: str | Path, voxel: float = 0.5, **kw) -> None:
    from skyplan.formats.voxels import write_voxel_map
    from skyplan.workspace import Workspace

    ws = Workspace(root)
    ws.voxels_dir.mkdir(parents=True, exist_ok=True)
    write_voxel_map(ws.occupancy, box_voxels(voxel, **kw))
