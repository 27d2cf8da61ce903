"""Ground-truth scenes: the built-in samples, mesh import, install into / load from a workspace.

A :class:`Scene` is a triangle mesh in local ENU metres (z up, ground at z = 0) with one
region label per triangle. ``get_scene`` takes a built-in name (``pavilion``, ``complex``,
``sculpture``, ``district``), the path of any mesh file Open3D reads (PLY, OBJ, glTF/GLB,
STL, OFF) or a CityJSON city model (``.json``; see ``skyplan/scenes/cityjson.py``). A mesh in
a projected CRS (``crs``) or a local mesh with a WGS84 ``origin`` is georeferenced
(``skyplan/scenes/georef.py``); the transform is kept as ``georef`` in ``scene.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skyplan.errors import InputError
from skyplan.formats.fields import describe
from skyplan.formats.meshes import native_quiet, read_mesh
from skyplan.scenes.georef import local_georef, projected_to_enu
from skyplan.workspace import Workspace, atomic_dir, read_json, write_json

SCENE_FORMAT = "skyplan-scene"
MESH_SUFFIXES = (".ply", ".obj", ".gltf", ".glb", ".stl", ".off", ".json")
MIN_EXTENT_M = 0.5
MAX_EXTENT_M = 5000.0
# Regions that only close the solids (slab underside and rim); never observable.
HIDDEN_LABELS = ("base",)


@dataclass
class Scene:
    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    labels: np.ndarray
    label_names: list[str]
    texture_seed: int = 0
    source: str = field(default="builtin")
    georef: dict | None = None  # how the source coordinates map to ENU (georef.py)

    def to_legacy(self):
        """The scene as an ``open3d.geometry.TriangleMesh`` (with triangle normals)."""
        import open3d as o3d

        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(self.vertices),
                                         o3d.utility.Vector3iVector(self.triangles))
        mesh.compute_triangle_normals()
        return mesh

    def to_tensor(self):
        """The scene as an ``open3d.t.geometry.TriangleMesh`` (float32), for ray casting."""
        import open3d as o3d

        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        return mesh

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def visible_mask(self) -> np.ndarray:
        """Triangles not in a hidden (closing-only) region."""
        hidden = [self.label_names.index(n) for n in HIDDEN_LABELS if n in self.label_names]
        return ~np.isin(self.labels, hidden)

    def triangle_areas(self) -> np.ndarray:
        p = self.vertices[self.triangles]
        return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)

    def crop(self, lo: np.ndarray, hi: np.ndarray, name: str) -> Scene:
        """The triangles whose centroid lies in the xy rectangle [lo, hi) (a block's scene)."""
        c = self.vertices[self.triangles].mean(axis=1)[:, :2]
        keep = np.all((c >= np.asarray(lo)) & (c < np.asarray(hi)), axis=1)
        used, tri = np.unique(self.triangles[keep], return_inverse=True)
        return Scene(name=name, vertices=self.vertices[used],
                     triangles=tri.reshape(-1, 3).astype(np.int32), labels=self.labels[keep],
                     label_names=list(self.label_names), texture_seed=self.texture_seed,
                     source=self.source)

    def object_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of everything but the ground and base regions (all when it has none)."""
        keep = np.ones(len(self.triangles), bool)
        for name in ("ground", *HIDDEN_LABELS):
            if name in self.label_names:
                keep &= self.labels != self.label_names.index(name)
        if not keep.any():
            return self.bounds
        p = self.vertices[np.unique(self.triangles[keep])]
        return p.min(axis=0), p.max(axis=0)


def builtin_names() -> list[str]:
    from skyplan.scenes.builtin import BUILTIN

    return sorted(BUILTIN)


def get_scene(name_or_path: str | Path, seed: int = 0, crs: str | None = None,
              origin: tuple[float, float, float] | None = None, heights: str = "amsl") -> Scene:
    """A built-in scene by name, or a mesh file imported, validated and placed in ENU."""
    from skyplan.scenes.builtin import BUILTIN

    key = str(name_or_path)
    if key in BUILTIN:
        if crs is not None:
            raise InputError("--crs applies to imported meshes, not to a built-in scene", key,
                             "use --origin LAT,LON,ALT to place a built-in scene")
        v, t, lab, names = BUILTIN[key]()
        georef = None if origin is None else local_georef(np.zeros(3), origin, heights)
        return Scene(name=key, vertices=np.asarray(v, float), triangles=np.asarray(t, np.int32),
                     labels=np.asarray(lab, np.int32), label_names=list(names),
                     texture_seed=seed, source="builtin", georef=georef)
    path = Path(key).expanduser()
    if not path.exists():
        raise InputError(f"unknown scene '{key}' (no such built-in scene or file)", key,
                         f"use one of {builtin_names()} or the path of a mesh file")
    return import_mesh(path, seed, crs, origin, heights)


def _read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray, str | None]:
    """Vertices, triangles and the file's own CRS (CityJSON only) of a mesh file."""
    if path.is_dir() or path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"not a mesh file (expected one of {', '.join(MESH_SUFFIXES)})",
                         str(path),
                         "pass a PLY, OBJ, glTF/GLB, STL or OFF mesh or a CityJSON model")
    if path.suffix.lower() == ".json":
        from skyplan.scenes.cityjson import read_cityjson

        return read_cityjson(path)
    import open3d as o3d

    with native_quiet():
        mesh = o3d.io.read_triangle_mesh(str(path))
    v = np.asarray(mesh.vertices, dtype=float)
    t = np.asarray(mesh.triangles, dtype=np.int64)
    if path.suffix.lower() in (".gltf", ".glb") and len(v):
        v = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    return v, t, None


def import_mesh(path: str | Path, seed: int = 0, crs: str | None = None,
                origin: tuple[float, float, float] | None = None,
                heights: str = "amsl") -> Scene:
    """Read a mesh (Open3D formats, CityJSON); check it is non-empty, finite and of a sensible
    size; place it in ENU and label it ``surface``. With ``crs`` (or a CityJSON file's own CRS)
    vertices are projected coordinates georeferenced exactly (georef.py); otherwise the mesh is
    re-centred (x, y centred on the origin, lowest point at z = 0), at ``origin`` when given.

    glTF/GLB files are +Y up by specification and are turned z-up (x, y, z) -> (x, -z, y);
    every other format is taken as z-up already.
    """
    path = Path(path)
    if path.is_dir() or path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"not a mesh file (expected one of {', '.join(MESH_SUFFIXES)})",
                         str(path), "pass a PLY, OBJ, glTF/GLB, STL, OFF or CityJSON mesh")
    v, t, file_crs = _read_mesh(path)
    crs = crs or file_crs
    if crs is not None and origin is not None:
        raise InputError("give --crs or --origin, not both", str(path),
                         "--crs for projected coordinates, --origin for a local mesh")
    if len(v) == 0 or len(t) == 0:
        raise InputError("mesh is empty or unreadable (no triangles)", str(path),
                         "export the model as a triangle mesh")
    if t.min() < 0 or t.max() >= len(v):
        raise InputError("mesh has triangle indices outside its vertex list", str(path),
                         "repair the mesh")
    if not np.all(np.isfinite(v)):
        raise InputError("mesh has non-finite vertex coordinates (NaN or inf)", str(path),
                         "repair or re-export the mesh")
    used = np.unique(t)
    lo, hi = v[used].min(axis=0), v[used].max(axis=0)
    extent = float((hi - lo).max())
    if not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        raise InputError(f"mesh extent {extent:.4g} m is outside {MIN_EXTENT_M}-{MAX_EXTENT_M:g} m",
                         str(path), "the mesh must be in metres; rescale it")
    p = v[t]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    keep = area > 1e-12 * extent**2
    if not keep.any():
        raise InputError("mesh has only degenerate triangles", str(path), "repair the mesh")
    t = t[keep]
    used, t = np.unique(t, return_inverse=True)
    t = t.reshape(-1, 3)
    v = v[used]
    if crs is not None:
        enu, georef = projected_to_enu(v, crs, heights)
    else:
        shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        enu, georef = v + shift, local_georef(shift, origin, heights)
    return Scene(name=path.stem, vertices=enu, triangles=t.astype(np.int32),
                 labels=np.zeros(len(t), np.int32), label_names=["surface"],
                 texture_seed=seed, source=str(path.resolve()), georef=georef)


def scene_info(scene: Scene) -> dict:
    lo, hi = scene.bounds
    areas = scene.triangle_areas()
    per = {n: float(areas[scene.labels == i].sum()) for i, n in enumerate(scene.label_names)}
    return {"format": SCENE_FORMAT, "version": 1, "name": scene.name, "source": scene.source,
            "texture_seed": int(scene.texture_seed), "label_names": list(scene.label_names),
            "hidden_labels": [n for n in HIDDEN_LABELS if n in scene.label_names],
            "bounds_min": lo.round(6).tolist(), "bounds_max": hi.round(6).tolist(),
            "area_m2": round(float(areas.sum()), 4),
            "visible_area_m2": round(float(areas[scene.visible_mask()].sum()), 4),
            "area_per_label_m2": {k: round(a, 4) for k, a in per.items()},
            "n_vertices": int(len(scene.vertices)), "n_triangles": int(len(scene.triangles)),
            "georef": scene.georef}


def install_scene(ws: Workspace, scene: Scene, seed: int | None = None) -> Path:
    """Write ``ws.gt_mesh``, ``ws.gt_labels`` and ``ws.scene_info`` (the folder atomically)."""
    import open3d as o3d

    if seed is not None:
        scene.texture_seed = int(seed)
    with atomic_dir(ws.scene_dir) as tmp:
        mesh_path = tmp / ws.gt_mesh.name
        if not o3d.io.write_triangle_mesh(str(mesh_path), scene.to_legacy(),
                                          write_ascii=False, write_vertex_normals=False):
            raise InputError("could not write the ground-truth mesh", str(ws.gt_mesh),
                             "check free disk space and permissions")
        np.save(tmp / ws.gt_labels.name, scene.labels.astype(np.int32))
        write_json(tmp / ws.scene_info.name, scene_info(scene))
    return ws.scene_dir


def read_gt_labels(ws: Workspace, n_triangles: int) -> np.ndarray:
    """Per-triangle region labels (int32), checked against the mesh's triangle count."""
    try:
        labels = np.load(ws.gt_labels, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"unreadable region labels ({err})", str(ws.gt_labels),
                         "re-create the workspace scene (skyplan init --scene ...)") from err
    if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"region labels have shape {labels.shape} and type {labels.dtype}, "
                         "expected one integer per triangle", str(ws.gt_labels),
                         "re-create the workspace scene (skyplan init --scene ...)")
    if len(labels) != n_triangles:
        raise InputError(f"{len(labels)} region labels for {n_triangles} mesh triangles",
                         str(ws.gt_labels), "re-create the workspace scene (skyplan init "
                         "--scene ...)")
    return labels.astype(np.int32)


def load_scene(ws: Workspace) -> Scene:
    """The ground-truth scene installed in a workspace."""
    if not ws.gt_mesh.exists():
        raise InputError("workspace has no ground-truth scene", str(ws.gt_mesh),
                         "create the workspace with `skyplan init WS --scene NAME|PATH`")
    fix = "re-create the workspace scene (skyplan init --scene ...)"
    info = read_json(ws.scene_info, "scene description")
    v, t = read_mesh(ws.gt_mesh, "ground-truth mesh", fix)
    n = info.get("n_triangles")
    if isinstance(n, int) and n != len(t):
        raise InputError(f"ground-truth mesh has {len(t)} triangles, scene.json says {n} "
                         "(truncated or replaced)", str(ws.gt_mesh), fix)
    labels = read_gt_labels(ws, len(t))
    try:
        names = [str(x) for x in info["label_names"]]
        return Scene(name=str(info["name"]), vertices=v, triangles=t.astype(np.int32),
                     labels=labels, label_names=names, texture_seed=int(info["texture_seed"]),
                     source=str(info.get("source", "builtin")), georef=info.get("georef"))
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"malformed scene description ({describe(err)})",
                         str(ws.scene_info), fix) from err
