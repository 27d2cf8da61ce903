"""`skyplan report`: one self-contained HTML page of a workspace's plan, and ``WS/plan.ply``.

The page (``WS/report.html``) opens offline: the 3D view is a compact WebGL viewer inlined
from ``report_viewer.js`` with the data inlined as base64 arrays: the ground-truth mesh (else
the fused mesh) coloured by how many valid views each part gets (:func:`coverage_on_mesh` on
that mesh, nearest sample per vertex), the camera frusta of every planned photo and the routes
of every sortie, both coloured by drone. Below it: the sorties, the compare table of this
workspace (and any ``--with`` workspaces) and the plots (coverage heat-maps, compare plots) as
inline PNGs. ``WS/plan.ply`` holds the same frusta and routes for MeshLab / CloudCompare.
"""

from __future__ import annotations

import base64
import html
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.images import planned_poses
from skyplan.formats.plan3d import write_plan_ply
from skyplan.formats.routes import Routes
from skyplan.geometry.pinhole import Pinhole
from skyplan.pipeline import record
from skyplan.workspace import Workspace, write_text

STEP = "report"
PALETTE = np.array([[230, 25, 75], [67, 99, 216], [60, 180, 75], [245, 130, 48],
                    [145, 30, 180], [0, 160, 160], [240, 50, 230], [128, 128, 0]], np.uint8)
VIEWER = Path(__file__).with_name("report_viewer.js")


@dataclass
class ReportResult:
    path: Path
    ply: Path
    n_triangles: int
    n_frusta: int
    n_route_segments: int


def drone_colors(routes: Routes) -> dict[str, np.ndarray]:
    return {d.id: PALETTE[i % len(PALETTE)] for i, d in enumerate(routes.drones)}


def frusta_segments(poses, depth: float) -> np.ndarray:
    """(8 P, 2, 3) segments per camera: apex to the 4 image corners, and the image rectangle
    at ``depth`` metres along the optical axis."""
    if not poses:
        return np.zeros((0, 2, 3))
    T = np.stack([p.world_T_cam for p in poses])
    K = poses[0].K
    w, h = poses[0].width, poses[0].height
    uv = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], float)
    rays = (np.linalg.inv(K) @ uv.T).T * depth                          # (4, 3) camera frame
    corners = np.einsum("pij,kj->pki", T[:, :3, :3], rays) + T[:, None, :3, 3]  # (P, 4, 3)
    apex = np.repeat(T[:, None, :3, 3], 4, axis=1)
    sides = np.stack([apex, corners], axis=2)                           # (P, 4, 2, 3)
    rim = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2)
    return np.concatenate([sides, rim], axis=1).reshape(-1, 2, 3)


def route_segments(routes: Routes) -> tuple[np.ndarray, list[str]]:
    """(S, 2, 3) flown segments of every sortie, and the drone of each."""
    segs, who = [], []
    for d in routes.drones:
        for s in d.sorties:
            p = np.array([w.position for w in s.waypoints], float).reshape(-1, 3)
            if len(p) > 1:
                segs.append(np.stack([p[:-1], p[1:]], axis=1))
                who += [d.id] * (len(p) - 1)
    return (np.concatenate(segs) if segs else np.zeros((0, 2, 3))), who


def _mesh(ws: Workspace) -> tuple[np.ndarray, np.ndarray, str]:
    import open3d as o3d

    path = ws.gt_mesh if ws.gt_mesh.exists() else ws.voxel_mesh
    if not path.exists():
        raise InputError("no mesh to show", str(ws.gt_mesh),
                         "create the workspace with --scene or run `skyplan fuse` first")
    m = o3d.io.read_triangle_mesh(str(path))
    return np.asarray(m.vertices, float), np.asarray(m.triangles, np.int64), ws.rel(path)


def coverage_colors(v: np.ndarray, t: np.ndarray, ws: Workspace, cfg: SkyplanConfig
                    ) -> tuple[np.ndarray, str]:
    """Per-vertex colours by valid view count (0 red, 1..k-1 amber, >= k green to teal)."""
    if not ws.viewpoints.exists():
        return np.full((len(v), 3), 0.75), "grey: no viewpoints yet"
    from scipy.spatial import cKDTree

    from skyplan.geometry.coverage import coverage_on_mesh

    res = coverage_on_mesh(v, t, None, None, ws.load_viewpoints(), cfg,
                           return_samples=True)
    smp = res["_samples"]
    _, nearest = cKDTree(smp["points"]).query(v)
    c = smp["count"][nearest].astype(float)
    k = cfg.planning.min_views
    ramp = np.array([[0.80, 0.15, 0.15], [0.95, 0.70, 0.15], [0.30, 0.70, 0.35],
                     [0.10, 0.55, 0.60]])
    x = np.clip(np.where(c < k, c / k, 1.0 + (c - k) / k), 0.0, 2.0) * 1.5  # 0..3
    i = np.minimum(x.astype(int), 2)
    f = (x - i)[:, None]
    col = ramp[i] * (1 - f) + ramp[i + 1] * f
    return col, (f"coverage: red 0 views, amber fewer than {k}, green {k}, teal {2 * k}+ "
                 f"({res['frac_ge3']:.1%} of the surface has {k} or more)")


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode()


def _normals(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    vn = np.zeros_like(v)
    np.add.at(vn, t.ravel(), np.repeat(fn, 3, axis=0))
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


def _png(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()


def _table(head: list[str], rows: list[list[str]]) -> str:
    e = html.escape
    return ("<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in head)
            + "</tr></thead><tbody>" + "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>"
                                                               for c in r) + "</tr>"
                                               for r in rows) + "</tbody></table>")


CSS = ("body{font-family:sans-serif;margin:1.5em;max-width:80em}canvas{border:1px solid #bbb;"
       "display:block;cursor:grab}table{border-collapse:collapse;margin:.5em 0 1em}"
       "td,th{border:1px solid #aaa;padding:.2em .5em;text-align:left}th{background:#eee}"
       ".sw{display:inline-block;width:1em;height:1em;vertical-align:middle;margin:0 .3em}"
       "img{max-width:100%}")


def run(ws: Workspace, cfg: SkyplanConfig, others: list[Path] | None = None) -> ReportResult:
    """Write ``WS/report.html`` and ``WS/plan.ply`` from what the workspace holds."""
    started = time.time()
    if not ws.routes.exists():
        raise InputError("no routes to report", str(ws.routes), "run `skyplan route` first")
    routes = ws.load_routes()
    colors = drone_colors(routes)
    v, t, mesh_name = _mesh(ws)
    vcol, legend = coverage_colors(v, t, ws, cfg)
    lo, hi = v.min(axis=0), v.max(axis=0)
    poses = planned_poses(routes, Pinhole.from_config(cfg.camera))
    depth = max(0.5, 0.06 * float(np.linalg.norm(hi - lo)))
    fr = frusta_segments(poses, depth)
    fr_col = np.repeat(np.stack([colors[p.drone] for p in poses]) if poses else
                       np.zeros((0, 3), np.uint8), 16, axis=0)
    rs, who = route_segments(routes)
    rs_col = np.repeat(np.stack([colors[d] for d in who]) if who else
                       np.zeros((0, 3), np.uint8), 2, axis=0)
    write_plan_ply(ws.plan_3d, np.concatenate([fr.reshape(-1, 3), rs.reshape(-1, 3)]),
                   np.concatenate([fr_col, rs_col]))
    allp = np.concatenate([v, fr.reshape(-1, 3), rs.reshape(-1, 3)])
    data = {"bounds": [allp.min(axis=0).round(3).tolist(), allp.max(axis=0).round(3).tolist()],
            "mesh": {"positions": _b64(v, "<f4"), "normals": _b64(_normals(v, t), "<f4"),
                     "colors": _b64(vcol, "<f4"), "indices": _b64(t.ravel(), "<u4")},
            "lines": [{"name": "frusta", "positions": _b64(fr.reshape(-1, 3), "<f4"),
                       "colors": _b64(fr_col / 255.0, "<f4")},
                      {"name": "routes", "positions": _b64(rs.reshape(-1, 3), "<f4"),
                       "colors": _b64(rs_col / 255.0, "<f4")}]}

    e = html.escape
    swatches = " ".join(f'<span class="sw" style="background:rgb{tuple(int(x) for x in c)}">'
                        f"</span>drone {e(d)}" for d, c in colors.items())
    sortie_rows = [[d.id, f"{k + 1} of {len(d.sorties)}", str(len(s.waypoints)),
                    str(sum(w.viewpoint_id is not None for w in s.waypoints)),
                    f"{s.length_m:.1f}", f"{s.duration_s / 60:.1f}"]
                   for d in routes.drones for k, s in enumerate(d.sorties)]
    from skyplan import compare as cmp

    res = cmp.compare([ws.root, *(others or [])])
    head = ["", *[Path(h).name if h else h for h in res.headers()[1:]]]
    compare_html = _table(head, [[label, *vals] for label, vals in res.rows()])
    plots = sorted(ws.coverage_dir.glob("heatmap_*.png")) if ws.coverage_dir.exists() else []
    with tempfile.TemporaryDirectory() as tmp:
        plots += res.plot(tmp) if len(res.valid) > 0 else []
        imgs = "".join(f'<figure><img alt="{e(p.stem)}" src="{_png(Path(p))}">'
                       f"<figcaption>{e(Path(p).stem)}</figcaption></figure>" for p in plots)
    n_photos = len(poses)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>skyplan plan: {e(ws.root.resolve().name)}</title>
<style>{CSS}</style></head><body>
<h1>Plan of {e(ws.root.resolve().name)}</h1>
<p>{len(routes.drones)} drones, {sum(len(d.sorties) for d in routes.drones)} sorties,
{n_photos} photos; makespan {routes.makespan_s / 60:.1f} min. Mesh: {e(mesh_name)}
({len(t)} triangles). {swatches}. {e(legend)}.</p>
<p><label><input type="checkbox" data-layer="mesh" checked> mesh</label>
<label><input type="checkbox" data-layer="frusta" checked> camera frusta</label>
<label><input type="checkbox" data-layer="routes" checked> routes</label></p>
<canvas id="view" width="960" height="600"></canvas>
<p id="status">loading the 3D view...</p>
<h2>Sorties</h2>
{_table(["drone", "sortie", "waypoints", "photos", "length m", "flight min"], sortie_rows)}
<h2>Compare</h2>
{compare_html}
<h2>Plots</h2>
{imgs or "<p>No plots yet (run `skyplan coverage`).</p>"}
<script type="application/json" id="plan-data">{json.dumps(data)}</script>
<script>
{VIEWER.read_text()}
</script>
</body></html>
"""
    write_text(ws.report, page)
    record(ws, STEP, cfg, started)
    return ReportResult(path=ws.report, ply=ws.plan_3d, n_triangles=len(t), n_frusta=n_photos,
                        n_route_segments=len(rs))
