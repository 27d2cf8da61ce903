"""`skyplan report`: plan.ply geometry, and the page in headless Chromium (no console errors,
the screenshot shows the mesh, the frusta and the routes in their drone colours)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from skyplan.formats.plan3d import read_plan_ply
from skyplan.formats.routes import DroneRoute, Routes, Sortie, Waypoint, write_routes
from skyplan.formats.viewpoints import Viewpoint, ViewpointSet, write_viewpoints
from skyplan.geometry.angles import world_T_cam
from skyplan.steps import init, report
from skyplan.workspace import Workspace

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Chromium's software GL notice when it reads the WebGL canvas back to composite the page
# (the canvas keeps its drawing buffer for screenshots): a driver message, not the page's.
READBACK_NOTICE = "GPU stall due to ReadPixels"


def console_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln and READBACK_NOTICE not in ln]


def ring_workspace(root) -> tuple[Workspace, Routes]:
    """The pavilion with 16 views on a ring around it, flown by two drones."""
    res = init.run(root, scene="pavilion")
    ws = Workspace(res.workspace)
    cfg = res.config
    vps = []
    for i in range(16):
        a = 2 * np.pi * i / 16
        pos = (18 * np.cos(a), 18 * np.sin(a), 8.0)
        yaw = float(np.degrees(np.arctan2(-pos[0], -pos[1])) % 360)  # compass: look inwards
        vps.append(Viewpoint(i, pos, yaw, -20.0, (0.0, 0.0, 3.0), 18.0, 0.002))
    write_viewpoints(ws.viewpoints, ViewpointSet(cfg.camera, vps))
    drones = []
    for k, fd in enumerate(cfg.fleet.drones):
        ap = tuple(fd.airport)
        mine = vps[8 * k:8 * k + 8]
        wps = [Waypoint(ap, None, 0.0, 0.0), Waypoint((ap[0], ap[1], 8.0), None, 0.0, 0.0)]
        wps += [Waypoint(v.position, v.id, v.yaw_deg, v.pitch_deg) for v in mine]
        wps += [Waypoint((ap[0], ap[1], 8.0), None, 0.0, 0.0), Waypoint(ap, None, 0.0, 0.0)]
        drones.append(DroneRoute(fd.id, ap, [Sortie(wps, 300.0, 120.0)]))
    routes = Routes(drones)
    write_routes(ws.routes, routes)
    return ws, routes


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    ws, routes = ring_workspace(tmp_path_factory.mktemp("rep") / "ws")
    res = report.run(ws, ws.load_config())
    return ws, routes, res


def test_console_filter_catches_page_errors(tmp_path):
    if CHROMIUM is None:
        pytest.skip("chromium is not installed")
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><script>console.error('x'); nope();</script></body></html>")
    assert len(console_lines(_chromium("--dump-dom", url=bad.as_uri()).stderr)) == 2


def test_plan_ply_has_frusta_and_routes(reported):
    ws, routes, res = reported
    pts, col, edges = read_plan_ply(ws.plan_3d)
    n_photos = 16
    n_route = sum(len(s.waypoints) - 1 for d in routes.drones for s in d.sorties)
    assert len(edges) == 8 * n_photos + n_route == res.n_frusta * 8 + res.n_route_segments
    seg = pts[edges]  # (E, 2, 3)
    # each camera's 4 side edges start at the camera centre and run along its view direction
    cams = [w for d in routes.drones for s in d.sorties for w in s.waypoints
            if w.viewpoint_id is not None]
    for i, w in enumerate(cams):
        sides = seg[8 * i:8 * i + 4]
        assert np.abs(sides[:, 0] - np.array(w.position)).max() < 1e-3
        axis = world_T_cam(np.array(w.position), w.yaw_deg, w.pitch_deg)[:3, 2]
        mid = sides[:, 1].mean(axis=0) - np.array(w.position)
        assert np.dot(mid / np.linalg.norm(mid), axis) > 0.999
    # routes: consecutive waypoints, coloured per drone (two colours)
    route_seg = seg[8 * n_photos:]
    first = routes.drones[0].sorties[0].waypoints
    assert np.abs(route_seg[0] - np.array([first[0].position, first[1].position])).max() < 1e-3
    assert len({tuple(c) for c in col[edges[8 * n_photos:, 0]]}) == 2
    html = ws.report.read_text()
    assert "<script" in html and "http" not in html.split("<body>", 1)[1].replace(
        "http://www.w3.org", "")  # nothing fetched from the network


def _chromium(*args, url):
    return subprocess.run([CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu",
                           "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                           "--enable-logging=stderr", "--v=0", "--window-size=1000,800",
                           "--virtual-time-budget=5000", *args, url],
                          capture_output=True, text=True, timeout=180)


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (scripts/sysdeps.sh "
                                              "installs it; apt-get install chromium)")
def test_report_renders_in_headless_chromium(reported, tmp_path):
    ws, routes, res = reported
    url = ws.report.resolve().as_uri()
    dom = _chromium("--dump-dom", url=url)
    assert console_lines(dom.stderr) == []
    assert (f"drawn: {res.n_triangles} triangles, {8 * res.n_frusta + res.n_route_segments} "
            "line segments") in dom.stdout
    shot = tmp_path / "shot.png"
    proc = _chromium(f"--screenshot={shot}", url=url)
    assert console_lines(proc.stderr) == []
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    canvas = img[180:770, 30:980]  # where the 960 x 600 canvas sits on the page
    bg = np.array([247, 247, 250])
    drawn = np.abs(canvas - bg).sum(axis=2) > 30
    assert drawn.mean() > 0.05  # not a blank canvas: the model fills part of it
    for rgb in report.PALETTE[:2]:  # each drone's frusta and routes are visible
        near = np.abs(canvas - rgb.astype(int)).sum(axis=2) < 60
        assert near.sum() > 200, rgb
    mesh_like = (np.abs(canvas - bg).sum(axis=2) > 60) & (canvas.max(axis=2) -
                                                          canvas.min(axis=2) > 40)
    assert mesh_like.sum() > 20000  # the coverage-coloured surface
