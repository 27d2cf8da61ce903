"""One mission file per battery sortie: co-located views merged, app limits, flight card, rig."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from litchi_wp.waypoint import Waypoint as LitchiWaypoint
from lxml import etree
from pymavlink import mavwp

from skyplan.config import config_from_dict, rig_names
from skyplan.errors import ConfigError, InfeasibleError, SafetyError
from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint
from skyplan.formats.voxels import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    VoxelMap,
    esdf_from_state,
    write_voxel_map,
)
from skyplan.missions import read_mission
from skyplan.missions.geodesy import GeoFrame
from skyplan.steps import export_missions
from skyplan.verdict import write_validation
from tests.mission_checks import check_plan, check_wpl_text, check_wpml
from tests.test_missions import AIR_A, make_ws

VOXEL = 0.1


def merge_routes(transit_off_m: float = 0.3) -> tuple[Routes, list[Waypoint]]:
    """A sortie at 6 m with: viewpoints 1.3 m apart, a pair 0.2 m apart, a cluster of three
    within 1.4 cm, and a transit point 0.3 m after a viewpoint, ``transit_off_m`` off the line."""
    ax, ay, az = AIR_A
    z = az + 6.0
    wps = [Waypoint(AIR_A, None, 0.0, 0.0), Waypoint((ax, ay, z), None, 0.0, 0.0)]
    x = ax + 2.0
    vid = 100
    for i in range(8):
        wps.append(Waypoint((x, ay + 3.0, z), vid, (37.0 * i) % 360, -10.0 - 5 * i))
        vid += 1
        if i == 2:  # a second view 0.2 m on
            wps.append(Waypoint((x + 0.2, ay + 3.0, z), vid, 200.0, -60.0))
            vid += 1
        if i == 4:  # two more views within 1.4 cm
            for dx, h in ((0.01, 90.0), (0.014, 270.0)):
                wps.append(Waypoint((x + dx, ay + 3.0, z), vid, h, -80.0))
                vid += 1
        if i == 6:  # a transit point 0.3 m on, off the line
            wps.append(Waypoint((x + 0.3, ay + 3.0 + transit_off_m, z), None, 0.0, 0.0))
        x += 1.3
    wps += [Waypoint((ax, ay, z), None, 0.0, 0.0), Waypoint(AIR_A, None, 0.0, 0.0)]
    return Routes([DroneRoute("A", AIR_A, [Sortie(wps, 100.0, 100.0)])]), wps


def free_map(ws, block: tuple | None = None) -> VoxelMap:
    """An occupancy grid free around the sortie (unknown border), optionally with an occupied
    box ``(lo, hi)``."""
    lo = np.array([-28.0, -28.0, -1.0])
    shape = (int(20 / VOXEL), int(10 / VOXEL), int(10 / VOXEL))
    state = np.full(shape, FREE, np.uint8)
    state[[0, -1], :, :] = UNKNOWN
    state[:, [0, -1], :] = UNKNOWN
    state[:, :, [0, -1]] = UNKNOWN
    if block is not None:
        idx = np.indices(shape).reshape(3, -1).T
        c = lo + idx * VOXEL
        inside = np.all((c >= block[0]) & (c <= block[1]), axis=1)
        state.reshape(-1)[inside] = OCCUPIED
    vm = VoxelMap(state, esdf_from_state(state, VOXEL), lo, VOXEL)
    write_voxel_map(ws.occupancy, vm)
    revalidate(ws)
    return vm


def revalidate(ws) -> None:
    """validation.json again, for the workspace's files and config as they are now."""
    from skyplan.formats.routes import read_routes

    write_validation(ws, ws.load_config(), read_routes(ws.routes), [])


def _vp_positions(wps: list[Waypoint]) -> dict[int, np.ndarray]:
    return {w.viewpoint_id: np.array(w.position) for w in wps if w.viewpoint_id is not None}


@pytest.fixture(scope="module")
def merged(tmp_path_factory):
    routes, wps = merge_routes()
    ws = make_ws(tmp_path_factory.mktemp("merge") / "ws", routes)
    free_map(ws)
    res = export_missions.run(ws, ws.load_config())
    return ws, res, wps


def test_one_file_per_sortie_every_format(merged):
    ws, _, _ = merged
    for fmt, ext in (("dji-wpml", ".kmz"), ("litchi-csv", ".csv"), ("qgc-plan", ".plan"),
                     ("mavlink-wpl", ".waypoints"), ("kml", ".kml"), ("geojson", ".geojson")):
        assert [p.name for p in sorted((ws.missions_dir / fmt).iterdir())] == \
            [f"A_sortie01of01{ext}"], fmt


@pytest.mark.parametrize("fmt, spacing", [("dji-wpml", 0.5), ("litchi-csv", 0.6)])
def test_merged_files_keep_spacing_and_every_photo(merged, fmt, spacing):
    ws, _, wps = merged
    cfg = ws.load_config()
    frame = GeoFrame(cfg.geo)
    path = ws.missions_dir / fmt / f"A_sortie01of01{'.kmz' if fmt == 'dji-wpml' else '.csv'}"
    (m,) = read_mission(path)
    enu = m.waypoint_enu(frame, np.asarray(AIR_A))
    gaps = np.linalg.norm(np.diff(enu, axis=0), axis=1)
    assert gaps.min() >= spacing - 0.01  # 1e-8 degree rounding
    want = [w for w in wps if w.viewpoint_id is not None]
    shots = [(w, s) for w, p in zip(m.waypoints, enu, strict=True) for s in w.shots]
    assert len(shots) == len(want)  # every view photographed once, in route order
    # co-located views share a waypoint: 0.2 m pair, 1.4 cm triple, transit folded in
    assert len(m.waypoints) == len(wps) - 2 - 1 - 2 - 1
    positions = {id(w): p for w, p in zip(m.waypoints, enu, strict=True)}
    for (item, shot), w in zip(shots, want, strict=True):
        assert np.linalg.norm(positions[id(item)] - np.array(w.position)) < spacing
        assert abs((shot.heading_deg - w.yaw_deg + 180) % 360 - 180) < 0.6  # Litchi 0..359
        assert abs(shot.pitch_deg - w.pitch_deg) < 0.01
        if fmt == "dji-wpml":
            assert shot.viewpoint_id == w.viewpoint_id
    multi = [w for w in m.waypoints if len(w.shots) > 1]
    assert sorted(len(w.shots) for w in multi) == [2, 3]
    if fmt == "dji-wpml":
        assert check_wpml(path) == []
        with zipfile.ZipFile(path) as zf:
            wl = etree.fromstring(zf.read("wpmz/waylines.wpml"))
        funcs = [a.findtext("{*}actionActuatorFunc") for a in
                 wl.iter("{http://www.dji.com/wpmz/1.0.6}action")]
        assert funcs.count("takePhoto") == len(want) and funcs.count("rotateYaw") == len(want)
    else:
        rows = path.read_text().splitlines()[1:]
        lw = [LitchiWaypoint.from_line(r) for r in rows]  # third-party parser accepts them
        assert 2 <= len(lw) <= 99
        assert sum(a.type.value == 1 for w in lw for a in w.actions) == len(want)


def test_mavlink_keeps_every_waypoint(merged):
    ws, _, wps = merged
    f = ws.missions_dir / "mavlink-wpl" / "A_sortie01of01.waypoints"
    assert check_wpl_text(f) == []
    loader = mavwp.MAVWPLoader()
    loader.load(str(f))
    nav = [loader.wp(i) for i in range(1, loader.count()) if loader.wp(i).command == 16]
    assert len(nav) == len(wps) - 2  # no minimum spacing: nothing merged
    assert check_plan(ws.missions_dir / "qgc-plan" / "A_sortie01of01.plan") == []


def test_index_and_flight_card(merged):
    ws, res, wps = merged
    index = json.loads((ws.missions_dir / "index.json").read_text())
    row = next(f for f in index["files"] if f["format"] == "litchi-csv")
    assert row["merged_photos"] == 3 and 0.19 < row["max_photo_shift_m"] < 0.21
    md = (ws.missions_dir / "flight-card.md").read_text()
    html = (ws.missions_dir / "flight-card.html").read_text()
    for text in (md, html):
        assert "litchi-csv/A_sortie01of01.csv" in text and "dji-wpml/A_sortie01of01.kmz" in text
        assert "Heading Mode: Custom" in text and "RTL_RETURN_ALT" in text
    lat = GeoFrame(ws.load_config().geo).to_geodetic(np.array([AIR_A]))[0][0]
    assert f"{lat:.7f}" in md
    assert html.startswith("<!DOCTYPE html>") and "<table>" in html


def test_chord_too_close_to_an_obstacle_is_refused(tmp_path):
    # the transit point 0.3 m after view 6, 0.3 m to its +y side, is folded into view 6; the
    # chord to view 7 replaces the bend. A voxel 1.5 m to the -y side of the chord near its
    # middle is >= 1.5 m from the validated route but not from the chord.
    routes, wps = merge_routes(transit_off_m=0.3)
    ws = make_ws(tmp_path / "ws", routes)
    k = next(i for i, w in enumerate(wps) if w.viewpoint_id is None and 2 < i < len(wps) - 2)
    v6, v7 = np.array(wps[k - 1].position), np.array(wps[k + 1].position)
    mid = v6 + np.array([0.6, -1.5, 0.0])  # a voxel centre of the grid
    vm = free_map(ws, (mid - 0.04, mid + 0.04))
    route = np.array([w.position for w in wps[k - 1:k + 2]])
    assert vm.segment_clearance(route[:-1], route[1:]).min() >= 1.5  # the route was safe
    assert vm.segment_clearance(v6[None], v7[None])[0] < 1.5         # the chord is not
    with pytest.raises(SafetyError, match="merged waypoints"):
        export_missions.run(ws, ws.load_config(), ["dji-wpml"])
    assert not ws.missions_dir.exists()
    export_missions.run(ws, ws.load_config(), ["qgc-plan"])  # nothing merged: exported


def test_merge_without_occupancy_is_refused(tmp_path):
    routes, _ = merge_routes()
    ws = make_ws(tmp_path / "ws", routes)
    with pytest.raises(SafetyError, match="no occupancy map"):
        export_missions.run(ws, ws.load_config(), ["litchi-csv"])
    assert not ws.missions_dir.exists()


def test_over_the_app_limit_is_refused(tmp_path):
    routes, _ = merge_routes()
    ws = make_ws(tmp_path / "ws", routes, export={"litchi_max_waypoints": 5})
    free_map(ws)
    with pytest.raises(InfeasibleError, match="Litchi allows at most 5"):
        export_missions.run(ws, ws.load_config())
    assert not ws.missions_dir.exists()


@pytest.mark.parametrize("rig", ["m350-p1-35mm", "mavic3e", "matrice4e", "m30t", "generic-ff"])
def test_rigs_pass_their_own_payload_check(tmp_path, rig):
    f = tmp_path / "c.yaml"
    f.write_text(f"rig: {rig}\n")
    from skyplan.config import load_config
    from skyplan.missions.payloads import PAYLOADS, check_payload

    cfg = load_config(f)
    assert cfg.rig == rig
    check_payload(cfg)
    pc = PAYLOADS.get(cfg.export.dji_payload_enum)
    if pc is not None:  # the camera is the declared payload's (its GSD is what was planned)
        assert (cfg.camera.width_px, cfg.camera.height_px) == (pc.width_px, pc.height_px)


def test_rigs_listed_and_file_keys_win(tmp_path):
    assert {"m350-p1-35mm", "mavic3e", "matrice4e", "m30t", "generic-ff"} <= set(rig_names())
    f = tmp_path / "c.yaml"
    f.write_text("preset: default\nrig: mavic3e\ndrone: {speed_mps: 3.0}\n")
    from skyplan.config import load_config

    cfg = load_config(f)
    assert cfg.camera.width_px == 5280 and cfg.export.dji_drone_enum == 77
    assert cfg.drone.speed_mps == 3.0 and cfg.drone.model == "dji-mavic-3-enterprise"
    (tmp_path / "bad.yaml").write_text("rig: nope\n")
    with pytest.raises(ConfigError, match="unknown rig 'nope'"):
        load_config(tmp_path / "bad.yaml")


def test_camera_not_the_payload_is_refused(tmp_path):
    ws = make_ws(tmp_path / "ws", export={"dji_payload_enum": 50})  # P1 declared, Sony planned
    with pytest.raises(ConfigError, match="not the declared payload Zenmuse P1"):
        export_missions.run(ws, ws.load_config(), ["qgc-plan"])
    assert not ws.missions_dir.exists()
    cfg = config_from_dict({"rig": "m350-p1-35mm", "camera": {"focal_mm": 24.0}})
    assert (cfg.camera.width_px, cfg.camera.focal_mm) == (8192, 24.0)  # P1 with a 24 mm lens
    ws2 = make_ws(tmp_path / "ws2", export={"dji_payload_enum": 50})
    ws2.save_config(cfg)
    revalidate(ws2)
    export_missions.run(ws2, ws2.load_config(), ["qgc-plan"])
