"""Real site coordinates: meshes in projected CRSs come out of the missions at their true place.

Truth is computed independently with pyproj (projected -> WGS84) and pyproj.Geod distances; the
mesh goes through `init --crs`, a route through its installed vertices, and `export-missions`.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pyproj
import pytest
from lxml import etree
from pymavlink import mavwp

from skyplan.errors import InputError
from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint, write_routes
from skyplan.scenes import load_scene
from skyplan.scenes.georef import enu_to_source, undulation
from skyplan.steps import export_missions, init
from skyplan.verdict import write_validation
from skyplan.workspace import Workspace
from tests.mission_checks import check_plan
from tests.util import run_cli

GEOD = pyproj.Geod(ellps="WGS84")
SITES = {"EPSG:28992": (155210.0, 463330.0, 2.5),   # RD New, Amersfoort; NAP heights
         "EPSG:32632": (691400.0, 5335600.0, 519.0)}  # UTM 32N near Munich: ~1.9 deg convergence


def write_site(path, x0, y0, z0) -> np.ndarray:
    """A 24 x 14 x 9 m block on an 80 x 60 m ground plate, as OBJ text in projected metres."""
    g = [(-40, -30), (40, -30), (40, 30), (-40, 30)]
    b = [(-12, -7), (12, -7), (12, 7), (-12, 7)]
    v = [(x0 + x, y0 + y, z0) for x, y in g] + [(x0 + x, y0 + y, z0) for x, y in b] \
        + [(x0 + x, y0 + y, z0 + 9.0) for x, y in b]
    f = [(0, 1, 2), (0, 2, 3), (8, 9, 10), (8, 10, 11)]
    for i in range(4):
        j = (i + 1) % 4
        f += [(4 + i, 4 + j, 8 + j), (4 + i, 8 + j, 8 + i)]
    path.write_text("".join(f"v {x:.4f} {y:.4f} {z:.4f}\n" for x, y, z in v)
                    + "".join(f"f {a + 1} {b_ + 1} {c + 1}\n" for a, b_, c in f))
    return np.array(v)


def matched_enu(ws, src: np.ndarray) -> np.ndarray:
    """The installed ENU vertex of each source vertex (readers may reorder vertices; the
    correspondence is found by mapping back, to 0.5 m, and the accuracy checked elsewhere)."""
    enu = load_scene(ws).vertices
    back = enu_to_source(json.loads(ws.scene_info.read_text())["georef"], enu)
    d = np.linalg.norm(back[None, :, :] - src[:, None, :], axis=2)
    assert enu.shape == src.shape and d.min(axis=1).max() < 0.5
    return enu[d.argmin(axis=1)]


def _site_ws(tmp_path, crs):
    x0, y0, z0 = SITES[crs]
    mesh = tmp_path / "site.obj"
    src = write_site(mesh, x0, y0, z0)
    res = init.run(tmp_path / "ws", scene=mesh, crs=crs)
    ws = Workspace(res.workspace)
    enu = matched_enu(ws, src)
    # a route over the roof corners (5 m above) from the ground plate's corner 0
    airport = tuple(enu[0])
    wps = [Waypoint(airport, None, 0.0, 0.0),
           Waypoint((airport[0], airport[1], airport[2] + 14.0), None, 0.0, 0.0)]
    wps += [Waypoint(tuple(enu[k] + [0, 0, 5.0]), 10 + k, 90.0, -45.0) for k in range(8, 12)]
    wps += [Waypoint((airport[0], airport[1], airport[2] + 14.0), None, 0.0, 0.0),
            Waypoint(airport, None, 0.0, 0.0)]
    routes = Routes([DroneRoute("A", airport, [Sortie(wps, 1.0, 1.0)])])
    write_routes(ws.routes, routes)
    write_validation(ws, ws.load_config(), routes, [])
    export_missions.run(ws, ws.load_config(), ["dji-wpml", "mavlink-wpl", "qgc-plan"])
    return ws, src


@pytest.mark.parametrize("crs", sorted(SITES))
def test_missions_at_true_wgs84_positions(tmp_path, crs):
    ws, src = _site_ws(tmp_path, crs)
    to_wgs = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    tlon, tlat = to_wgs.transform(src[8:12, 0], src[8:12, 1])
    # DJI: <coordinates>lon,lat</coordinates> of the photo waypoints
    with zipfile.ZipFile(ws.missions_dir / "dji-wpml" / "A_sortie01of01.kmz") as zf:
        wl = etree.fromstring(zf.read("wpmz/waylines.wpml"))
    coords = [c.text.split(",") for c in wl.iter("{http://www.opengis.net/kml/2.2}coordinates")]
    lon, lat = np.array(coords, float)[1:5].T
    _, _, dist = GEOD.inv(lon, lat, tlon, tlat)
    assert np.abs(dist).max() < 0.05, dist
    # MAVLink (pymavlink): positions and heights above the take-off point
    loader = mavwp.MAVWPLoader()
    loader.load(str(ws.missions_dir / "mavlink-wpl" / "A_sortie01of01.waypoints"))
    nav = [loader.wp(i) for i in range(1, loader.count()) if loader.wp(i).command == 16][1:5]
    _, _, dist = GEOD.inv([w.y for w in nav], [w.x for w in nav], tlon, tlat)
    assert np.abs(dist).max() < 0.05, dist
    rel_true = src[8:12, 2] + 5.0 - src[0, 2]
    assert np.abs(np.array([w.z for w in nav]) - rel_true).max() < 0.05
    # the transform is kept: ENU maps back to the mesh's own coordinates
    info = json.loads(ws.scene_info.read_text())
    assert info["georef"]["crs"] == crs and info["georef"]["heights"] == "amsl"
    back = enu_to_source(info["georef"], matched_enu(ws, src))
    assert np.abs(back - src).max() < 1e-3
    cfg = ws.load_config()
    assert cfg.geo.height_ref == "amsl"
    n = undulation(cfg.geo.lat_deg, cfg.geo.lon_deg)
    assert cfg.export.geoid_undulation_m == (None if n is None else round(n, 3))
    # QGC: home at the airport's AMSL height, the site fenced, the airport a rally point
    plan = json.loads((ws.missions_dir / "qgc-plan" / "A_sortie01of01.plan").read_text())
    assert check_plan(ws.missions_dir / "qgc-plan" / "A_sortie01of01.plan") == []
    home = plan["mission"]["plannedHomePosition"]
    assert abs(home[2] - src[0, 2]) < 0.05  # the plate corner's true AMSL height
    (fence,) = plan["geoFence"]["polygons"]
    flat, flon = np.array(fence["polygon"]).T
    assert fence["inclusion"] and flat.min() < tlat.min() and flat.max() > tlat.max()
    assert flon.min() < tlon.min() and flon.max() > tlon.max()
    (rally,) = plan["rallyPoints"]["points"]
    _, _, d = GEOD.inv(rally[1], rally[0], *to_wgs.transform(src[0, 0], src[0, 1]))
    assert abs(d) < 0.05


def test_local_mesh_at_origin_and_bad_input(tmp_path):
    mesh = tmp_path / "local.obj"
    src = write_site(mesh, 3.0, 4.0, 1.0)
    res = init.run(tmp_path / "ws", scene=mesh, origin="47.5,8.25,410", heights="ellipsoid")
    cfg = res.config
    assert (cfg.geo.lat_deg, cfg.geo.lon_deg, cfg.geo.height_m) == (47.5, 8.25, 410.0)
    assert cfg.geo.height_ref == "ellipsoid"
    ws = Workspace(res.workspace)
    info = json.loads(ws.scene_info.read_text())["georef"]
    assert info["kind"] == "local" and info["mesh_shift"] == [-3.0, -4.0, -1.0]
    assert np.abs(enu_to_source(info, matched_enu(ws, src)) - src).max() < 1e-6
    for kw, key in (({"crs": "EPSG:4326"}, "not a projected CRS"),
                    ({"crs": "EPSG:999999"}, "unknown CRS"),
                    ({"origin": "47.5,8.25"}, "is not LAT,LON,ALT"),
                    ({"crs": "EPSG:32632", "origin": "47.5,8.25,1"}, "not both")):
        with pytest.raises(InputError, match=key):
            init.run(tmp_path / f"bad{len(key)}", scene=mesh, **kw)
        assert not (tmp_path / f"bad{len(key)}").exists()
    proc = run_cli("init", tmp_path / "cli", "--scene", mesh, "--crs", "EPSG:4326")
    assert proc.returncode != 0 and len(proc.stderr.strip().splitlines()) == 1


def test_cityjson_import(tmp_path):
    x0, y0 = 155100.0, 463200.0
    doc = {"type": "CityJSON", "version": "2.0",
           "transform": {"scale": [0.001, 0.001, 0.001], "translate": [x0, y0, 0.0]},
           "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
           "CityObjects": {"b1": {"type": "Building", "geometry": [
               {"type": "MultiSurface", "lod": "0", "boundaries": [[[0, 3, 2, 1]]]},
               {"type": "Solid", "lod": "2", "boundaries": [[
                   [[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]],
                   [[2, 3, 7, 6]], [[3, 0, 4, 7]]]]}]}},
           "vertices": [[0, 0, 0], [10000, 0, 0], [10000, 8000, 0], [0, 8000, 0],
                        [0, 0, 6000], [10000, 0, 6000], [10000, 8000, 6000], [0, 8000, 6000]]}
    path = tmp_path / "city.json"
    path.write_text(json.dumps(doc))
    res = init.run(tmp_path / "ws", scene=path)
    ws = Workspace(res.workspace)
    sc = load_scene(ws)
    assert len(sc.triangles) == 12  # the LoD2 solid's 6 quads, triangulated; LoD0 dropped
    assert sc.georef["crs"] == "EPSG:28992"  # horizontal part of EPSG:7415 (RD + NAP)
    area = sc.triangle_areas().sum()
    assert area == pytest.approx(2 * (10 * 8 + 10 * 6 + 8 * 6), rel=1e-3)  # RD scale ~1.0001
    lon, lat = pyproj.Transformer.from_crs("EPSG:28992", "EPSG:4326",
                                           always_xy=True).transform(x0 + 5, y0 + 4)
    assert abs(res.config.geo.lat_deg - lat) < 1e-7 and abs(res.config.geo.lon_deg - lon) < 1e-7
    bad = dict(doc, vertices=doc["vertices"][:5])  # indices 5..7 now dangle
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="vertex index outside"):
        init.run(tmp_path / "ws2", scene=tmp_path / "bad.json")
    (tmp_path / "bad2.json").write_text(json.dumps(dict(doc, type="FeatureCollection")))
    with pytest.raises(InputError, match="not 'CityJSON'"):
        init.run(tmp_path / "ws3", scene=tmp_path / "bad2.json")
    # importing cjio must not change how this process writes JSON (cjio patches the encoder)
    assert json.dumps(0.123456789012) == "0.123456789012"
