"""Seeded random-scene safety campaign: 200 small scenes planned end to end (viewpoints ->
`assign` -> `route`), every route checked against the ground-truth geometry by an independent
checker (Open3D ray-casting distance queries along densely sampled segments).

Scenes mix boxes, overhangs (a slab on one post), courtyards (four walls with one gap) and thin
poles. To stay within CI time the scan and fuse steps are bypassed: the occupancy map is built
from the ground-truth solids at the planning resolution (a voxel is occupied when its cube meets
a solid — the map a perfect scan would give), and the viewpoints are stand-off points in front of
each face, kept where the map allows them. What is tested is the planner and its safety check:
nothing in a plan may come closer than ``drone.safety_distance_m`` to the true surface (the
take-off column is exempt from the clearance to the ground only, as validate documents), and
every viewpoint must be flown exactly once, where it was planned.

What the map model guarantees, and what is asserted: the clearance of planner and validator is
the ESDF between non-free voxel *centres* minus half a voxel's diagonal (sqrt(3)/2 voxel): a
solid's edge or corner may sit anywhere inside the voxel it marks, up to that far from its
centre. So no segment may come closer than the safety distance itself to the true surface.
(With half a voxel taken off, an earlier version of this campaign found 2 of 3578 segments at
0.967 and 0.980 m with 1.0 m safety, next to box corners.)
"""

from __future__ import annotations

import shutil
from collections import Counter

import numpy as np
import open3d as o3d
import open3d.core as o3c
import pytest

from skyplan.errors import InfeasibleError
from skyplan.formats.routes import read_routes
from skyplan.steps import assign, route
from tests.routing_scenes import box_map, config, viewpoint_set
from tests.test_route import _workspace

N_SCENES = 200
VOXEL = 0.5
SAFETY = 1.0
STEP = 0.05  # m between the checker's samples along a segment
LO, HI = (-12.0, -12.0, -1.0), (12.0, 12.0, 10.0)
FLEET = [{"id": "A", "airport": (-10.5, -10.5, 0.0)}, {"id": "B", "airport": (10.5, -10.5, 0.0)}]


def random_scene(rng: np.random.Generator) -> tuple[str, list[tuple[np.ndarray, np.ndarray]]]:
    """A kind and its solid boxes (lo, hi) inside x, y in [-8, 8] (the ground is added apart)."""
    kind = str(rng.choice(["boxes", "overhang", "courtyard", "poles", "mixed"]))
    boxes = []

    def box(cx, cy, w, d, z0, z1):
        boxes.append((np.array([cx - w / 2, cy - d / 2, z0]),
                      np.array([cx + w / 2, cy + d / 2, z1])))

    if kind in ("boxes", "mixed"):
        for _ in range(rng.integers(1, 4)):
            box(rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(1, 4), rng.uniform(1, 4), 0.0,
                rng.uniform(2, 7))
    if kind in ("overhang", "mixed"):
        cx, cy = rng.uniform(-4, 4, 2)
        h = rng.uniform(3, 6)
        box(cx, cy, 0.6, 0.6, 0.0, h)  # the post
        ox, oy = rng.uniform(-1.5, 1.5, 2)
        box(cx + ox, cy + oy, rng.uniform(3, 5), rng.uniform(3, 5), h, h + rng.uniform(0.3, 0.8))
    if kind == "courtyard":
        cx, cy = rng.uniform(-1.5, 1.5, 2)
        s, t, h = rng.uniform(9, 12), 0.6, rng.uniform(2.5, 5)
        gap = rng.uniform(3.5, 5)
        box(cx, cy + s / 2, s, t, 0.0, h)  # north wall
        box(cx - s / 2, cy, t, s, 0.0, h)  # west
        box(cx + s / 2, cy, t, s, 0.0, h)  # east
        side = (s - gap) / 2  # the south wall has a gap in the middle
        box(cx - s / 2 + side / 2, cy - s / 2, side, t, 0.0, h)
        box(cx + s / 2 - side / 2, cy - s / 2, side, t, 0.0, h)
    if kind in ("poles", "mixed"):
        for _ in range(rng.integers(2, 5)):
            w = rng.uniform(0.15, 0.35)
            box(rng.uniform(-6, 6), rng.uniform(-6, 6), w, w, 0.0, rng.uniform(4, 8))
    return kind, boxes


def occupancy(boxes):
    """The map a perfect scan gives: voxels whose cube meets a solid are occupied."""
    h = 0.5 * VOXEL
    grown = [(lo - h, hi + h) for lo, hi in boxes]
    return box_map(lo=LO, hi=HI, voxel=VOXEL, boxes=grown)


def viewpoints(boxes, vm, rng, n_max=8):
    """Stand-off points 2.5 m in front of each vertical face and above each top, kept where the
    map has room for them; at most ``n_max``."""
    pts, yaws = [], []
    for lo, hi in boxes:
        c = 0.5 * (lo + hi)
        z = float(np.clip(c[2], 2.5, 8.0))
        for n, yaw in (((1, 0), 90.0), ((-1, 0), 270.0), ((0, 1), 0.0), ((0, -1), 180.0)):
            half = 0.5 * (hi - lo)[:2] @ np.abs(n)
            p = np.array([c[0] + n[0] * (half + 2.5), c[1] + n[1] * (half + 2.5), z])
            pts.append(p)
            yaws.append((yaw + 180.0) % 360.0)  # look back at the face
        pts.append(np.array([c[0], c[1], min(hi[2] + 2.5, 9.0)]))
        yaws.append(0.0)
    pts, yaws = np.array(pts), np.array(yaws)
    ok = (vm.clearance(pts) >= SAFETY + 0.3) & (pts[:, 2] >= 2.0)
    idx = np.nonzero(ok)[0]
    idx = rng.permutation(idx)[:n_max]
    return pts[np.sort(idx)], yaws[np.sort(idx)]


def gt_scenes(boxes):
    """Ray-casting scenes of the true solids with and without the ground."""
    def scene(with_ground):
        rc = o3d.t.geometry.RaycastingScene()
        parts = list(boxes) + ([(np.array([-30.0, -30.0, -1.0]), np.array([30.0, 30.0, 0.0]))]
                               if with_ground else [])
        for lo, hi in parts:
            m = o3d.geometry.TriangleMesh.create_box(*(hi - lo)).translate(lo)
            rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
        return rc
    return scene(True), scene(False)


def check_plan(routes, boxes, vps: np.ndarray) -> dict:
    """Independent check: true clearance along every segment, each viewpoint flown once."""
    full, objects = gt_scenes(boxes)
    out = {"segments": 0, "samples": 0, "violations": 0,
           "min_margin": np.inf}
    seen: Counter = Counter()
    for d in routes.drones:
        ap = np.asarray(d.airport)
        for s in d.sorties:
            P = np.array([w.position for w in s.waypoints])
            for w in s.waypoints:
                if w.viewpoint_id is not None:
                    seen[w.viewpoint_id] += 1
                    assert np.allclose(w.position, vps[w.viewpoint_id], atol=2e-3)
            a, b = P[:-1], P[1:]
            col = (np.linalg.norm(a[:, :2] - ap[:2], axis=1) < 2e-3) & \
                  (np.linalg.norm(b[:, :2] - ap[:2], axis=1) < 2e-3)
            for rc, sel in ((full, ~col), (objects, col)):
                if not sel.any():
                    continue
                L = np.linalg.norm(b[sel] - a[sel], axis=1)
                m = int(np.ceil(L.max() / STEP)) + 1
                t = np.linspace(0.0, 1.0, m)
                q = a[sel, None, :] + t[None, :, None] * (b[sel] - a[sel])[:, None, :]
                dist = rc.compute_distance(o3c.Tensor(q.reshape(-1, 3).astype(np.float32)))
                dist = dist.numpy()
                out["samples"] += dist.size
                low = dist.reshape(len(q), m).min(axis=1)
                out["violations"] += int(np.count_nonzero(low < SAFETY - 1e-3))
                out["min_margin"] = min(out["min_margin"], float(dist.min()) - SAFETY)
            out["segments"] += len(a)
    out["lost"] = len(set(range(len(vps))) - set(seen))
    out["duplicated"] = sum(1 for c in seen.values() if c > 1)
    return out


@pytest.mark.slow
def test_random_scene_safety_campaign(tmp_path, capsys):
    rng = np.random.default_rng(2026)
    cfg = config(fleet=FLEET, planning={"occupancy_voxel_m": VOXEL},
                 drone={"safety_distance_m": SAFETY})
    totals: Counter = Counter()
    kinds: Counter = Counter()
    min_margin = np.inf
    for i in range(N_SCENES):
        kind, boxes = random_scene(rng)
        vm = occupancy(boxes)
        pts, yaws = viewpoints(boxes, vm, rng)
        kinds[kind] += 1
        if len(pts) == 0:
            totals["no viewpoint"] += 1
            continue
        root = tmp_path / f"s{i:03d}"
        ws = _workspace(root, vm, viewpoint_set(pts, yaw=yaws), cfg)
        try:
            assign.run(ws, cfg)
            route.run(ws, cfg)
        except InfeasibleError:
            totals["refused as infeasible"] += 1
            shutil.rmtree(root)
            continue
        res = check_plan(read_routes(ws.routes), boxes, pts)
        totals["planned"] += 1
        totals["viewpoints"] += len(pts)
        for k in ("segments", "samples", "violations", "lost", "duplicated"):
            totals[k] += res[k]
        min_margin = min(min_margin, res["min_margin"])
        shutil.rmtree(root)
    with capsys.disabled():
        print(f"\nsafety campaign: {N_SCENES} random scenes ({dict(sorted(kinds.items()))}); "
              f"planned {totals['planned']}, refused {totals['refused as infeasible']}, "
              f"no viewpoint {totals['no viewpoint']}; {totals['viewpoints']} viewpoints, "
              f"{totals['segments']} segments, {totals['samples']} ground-truth distance "
              f"samples; clearance violations {totals['violations']} (segments closer than the "
              f"safety distance to the true surface); viewpoints lost {totals['lost']}, duplicated "
              f"{totals['duplicated']}; smallest true clearance {SAFETY + min_margin:.3f} m "
              f"(safety {SAFETY} m)")
    assert totals["planned"] >= 0.9 * N_SCENES
    assert totals["violations"] == 0 and totals["lost"] == 0 and totals["duplicated"] == 0
