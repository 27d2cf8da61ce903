"""Built-in scenes are closed, labelled, in metres with ground at z = 0; mesh import."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from skyplan.errors import InputError
from skyplan.scenes import HIDDEN_LABELS, builtin_names, get_scene, import_mesh, load_scene
from skyplan.workspace import Workspace
from tests.util import run_cli


@pytest.fixture(scope="module")
def scenes():
    return {n: get_scene(n, seed=3) for n in builtin_names()}


def _rc(scene):
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                     o3d.core.Tensor(scene.triangles.astype(np.uint32)))
    return rc


def _cast(rc, origins, dirs):
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    ans = rc.cast_rays(o3d.core.Tensor(rays))
    return ans["t_hit"].numpy(), ans["primitive_ids"].numpy()


@pytest.mark.parametrize("name", ["pavilion", "complex", "sculpture"])
def test_builtin_scene_valid(scenes, name):
    s = scenes[name]
    v, t = s.vertices, s.triangles
    assert len(t) <= 50_000 and np.all(np.isfinite(v))
    # closed and consistently oriented: every directed edge once, its reverse once
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    directed = np.unique(e, axis=0)
    assert len(directed) == len(e)
    assert len(np.unique(np.sort(e, axis=1), axis=0)) * 2 == len(e)
    p = v[t]
    volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
    assert volume > 0  # outward normals
    # labels cover every triangle; every region exists
    assert s.labels.shape == (len(t),) and s.labels.min() >= 0
    assert s.labels.max() < len(s.label_names)
    assert set(np.unique(s.labels)) == set(range(len(s.label_names)))
    assert s.texture_seed == 3
    # ground top at z = 0 and nothing visible below it
    ground = s.label_names.index("ground")
    gz = p[s.labels == ground][..., 2]
    assert np.allclose(gz, 0.0)
    vis = s.visible_mask()
    assert p[vis][..., 2].min() >= -1e-9
    lo, hi = s.object_bounds()
    size = (hi - lo)[:2].max()
    expected = {"pavilion": (10, 14), "complex": (35, 45), "sculpture": (2.0, 5)}[name]
    assert expected[0] <= size <= expected[1]
    glo, ghi = s.bounds
    assert np.all(glo[:2] <= lo[:2] - 14.9) and np.all(ghi[:2] >= hi[:2] + 14.9)
    required = {"pavilion": {"ground", "roof", "facade", "eave_underside", "column"},
                "complex": {"ground", "roof", "courtyard_facade", "overhang_underside"},
                "sculpture": {"ground", "sculpture", "plinth"}}[name]
    assert required <= set(s.label_names)
    assert set(HIDDEN_LABELS) <= set(s.label_names)


def _normals(s):
    p = s.vertices[s.triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True), p.mean(axis=1)


def test_pavilion_deep_eaves_over_open_ground(scenes):
    s = scenes["pavilion"]
    n, c = _normals(s)
    eave = s.labels == s.label_names.index("eave_underside")
    assert np.all(n[eave, 2] < -0.99)  # face down
    # straight below an eave triangle is open ground
    rc = _rc(s)
    org = c[eave] - [0, 0, 1e-3]
    t_hit, prim = _cast(rc, org, np.tile([0.0, 0.0, -1.0], (len(org), 1)))
    over_ground = (s.labels[prim] == s.label_names.index("ground")) & (t_hit > 2.5)
    assert over_ground.mean() > 0.5
    # the overhang is deep: eave points >= 1.5 m (horizontally) from every support
    supports = np.isin(s.labels, [s.label_names.index("column"), s.label_names.index("facade")])
    sup_xy = s.vertices[np.unique(s.triangles[supports])]
    sup_xy = sup_xy[sup_xy[:, 2] < 3.0][:, :2]
    ev = s.vertices[np.unique(s.triangles[eave][over_ground])]
    gap = np.linalg.norm(ev[:, None, :2] - sup_xy[None], axis=2).min(axis=1)
    assert gap.max() >= 1.5


def test_complex_courtyards_and_overhangs(scenes):
    s = scenes["complex"]
    n, c = _normals(s)
    court = s.labels == s.label_names.index("courtyard_facade")
    assert np.all(np.abs(n[court, 2]) < 1e-6) and court.sum() > 50
    over = s.labels == s.label_names.index("overhang_underside")
    assert np.all(n[over, 2] < -0.99) and over.sum() > 10
    rc = _rc(s)
    # a courtyard is open to the sky and enclosed by courtyard facades on all four sides
    centre = np.array([[-9.0, 0.0, 2.0]])
    up, _ = _cast(rc, centre, np.array([[0.0, 0.0, 1.0]]))
    assert np.isinf(up[0])
    dirs = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    t_hit, prim = _cast(rc, np.repeat(centre, 4, 0), dirs)
    assert np.all(np.isfinite(t_hit))
    assert np.all(s.labels[prim] == s.label_names.index("courtyard_facade"))
    # overhangs have open ground below them
    org = c[over] - [0, 0, 1e-3]
    t_hit, prim = _cast(rc, org, np.tile([0.0, 0.0, -1.0], (len(org), 1)))
    assert np.all(np.isfinite(t_hit)) and (t_hit > 2.5).mean() > 0.9


def _box_mesh(size, offset):
    m = o3d.geometry.TriangleMesh.create_box(*size)
    m.translate(offset)
    m = m.subdivide_midpoint(1)
    m.compute_triangle_normals()
    m.compute_vertex_normals()
    return m


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_mesh_import_round_trip(tmp_path, suffix):
    m = _box_mesh((8.0, 5.0, 3.0), (100.0, -40.0, 7.0))
    path = tmp_path / f"building{suffix}"
    assert o3d.io.write_triangle_mesh(str(path), m)
    s = import_mesh(path, seed=5)
    assert len(s.triangles) == len(m.triangles)
    lo, hi = s.bounds
    assert np.allclose(lo, [-4.0, -2.5, 0.0], atol=1e-5)
    assert np.allclose(hi, [4.0, 2.5, 3.0], atol=1e-5)
    assert np.isclose(s.triangle_areas().sum(), m.get_surface_area(), rtol=1e-5)
    assert s.label_names == ["surface"] and np.all(s.labels == 0)
    assert s.texture_seed == 5 and s.name == "building"


def _write_ascii_ply(path, verts, tris):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(verts)}", "property float x",
             "property float y", "property float z", f"element face {len(tris)}",
             "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(str(x) for x in v) for v in verts]
    lines += ["3 " + " ".join(str(i) for i in t) for t in tris]
    path.write_text("\n".join(lines) + "\n")


def test_bad_meshes(tmp_path):
    tri = [[0, 1, 2], [0, 2, 3]]
    cases = {
        "empty.ply": ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [], "empty"),
        "nan.ply": ([[0, 0, 0], [5, 0, 0], [5, 5, "nan"], [0, 5, 0]], tri, "non-finite"),
        "tiny.ply": ([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0], [0, 0.01, 0]], tri, "extent"),
        "huge.ply": ([[0, 0, 0], [9000, 0, 0], [9000, 9000, 0], [0, 9000, 0]], tri, "extent"),
    }
    for name, (v, t, msg) in cases.items():
        path = tmp_path / name
        _write_ascii_ply(path, v, t)
        with pytest.raises(InputError) as err:
            import_mesh(path)
        assert msg in str(err.value) and str(path) in str(err.value), name
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    with pytest.raises(InputError, match="not a mesh file"):
        get_scene(txt)
    with pytest.raises(InputError, match="unknown scene"):
        get_scene("no-such-scene")


def test_init_with_scene_and_bad_scene(tmp_path):
    ws = tmp_path / "ws"
    r = run_cli("init", ws, "--scene", "sculpture", check=True)
    assert "sculpture" in r.stderr
    s = load_scene(Workspace(ws))
    ref = get_scene("sculpture")
    assert np.allclose(s.vertices, ref.vertices) and np.array_equal(s.labels, ref.labels)
    info = __import__("json").loads((ws / "scene" / "scene.json").read_text())
    assert info["texture_seed"] == 0 and info["label_names"] == ref.label_names
    assert info["area_m2"] > 0 and len(info["bounds_min"]) == 3
    bad = tmp_path / "bad.ply"
    _write_ascii_ply(bad, [[0, 0, 0], [5, 0, 0], [5, 5, "nan"]], [[0, 1, 2]])
    r = run_cli("init", tmp_path / "ws2", "--scene", bad)
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    assert str(bad) in r.stderr and "non-finite" in r.stderr
    assert not (tmp_path / "ws2").exists()


def _write_glb(path, verts, tris):
    """A minimal binary glTF 2.0 file (one mesh, float32 positions, uint32 indices)."""
    import json
    import struct

    v = np.asarray(verts, np.float32)
    t = np.asarray(tris, np.uint32).ravel()
    vb, ib = v.tobytes(), t.tobytes()

    def pad(b, c=b"\0"):
        return b + c * (-len(b) % 4)

    blob = pad(vb) + pad(ib)
    gl = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
          "nodes": [{"mesh": 0}],
          "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
          "buffers": [{"byteLength": len(blob)}],
          "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(vb)},
                          {"buffer": 0, "byteOffset": len(pad(vb)), "byteLength": len(ib)}],
          "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(v), "type": "VEC3",
                         "min": v.min(0).tolist(), "max": v.max(0).tolist()},
                        {"bufferView": 1, "componentType": 5125, "count": len(t),
                         "type": "SCALAR"}]}
    js = pad(json.dumps(gl).encode(), b" ")
    body = (struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(blob), 0x004E4942) + blob)
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)


def test_glb_import_is_turned_z_up(tmp_path):
    # glTF is +Y up: a box 8 wide (x), 3 tall (y) and 5 deep (z) must stand 3 m tall
    m = o3d.geometry.TriangleMesh.create_box(8.0, 3.0, 5.0)
    m.translate((10.0, 2.0, -4.0))
    path = tmp_path / "tower.glb"
    _write_glb(path, np.asarray(m.vertices), np.asarray(m.triangles))
    s = import_mesh(path)
    lo, hi = s.bounds
    assert np.allclose(hi - lo, [8.0, 5.0, 3.0], atol=1e-5) and np.isclose(lo[2], 0.0)
    p = s.vertices[s.triangles]
    volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
    assert np.isclose(volume, 120.0, rtol=1e-5)  # a proper rotation keeps the orientation
