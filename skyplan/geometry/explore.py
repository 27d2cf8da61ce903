"""The scanning ball's exploration path: rings, outer rings, an overhead grid and descents.

The path is built from the scene's bounding box, so it works on any mesh: a close low pass
that looks up under eaves and overhangs; rounded-rectangle rings at the working distance
around the footprint (the Minkowski sum of the box with a disc, hence never closer than that
to anything inside the box) at several heights from the lowest safe height up to above the
roof line; outer rings that observe free space far
from the surfaces; a lawn-mower grid above the roof; and vertical descents from that grid into
pits and courtyards wherever the column below stays clear; plus a short climb above each
fleet airport, where the drones take off. Every waypoint and the polyline
between them is then checked densely against the mesh's distance field, pushed out or
dropped, and the result is refused (SafetyError) if it still comes closer than the safety
distance anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import SafetyError
from skyplan.geometry.angles import heading_from_atan2
from skyplan.geometry.raycast import DepthRenderer


def estimate_poses(lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig, scale: float) -> float:
    """Rough number of scan poses (without descents) at a given spacing scale."""
    sc = cfg.scan
    sp, step, d = sc.spacing_m * scale, sc.ring_step_m * scale, sc.standoff_m
    w, h, top = (hi - lo)[0], (hi - lo)[1], hi[2]
    ring = 2 * (w + h) + 2 * np.pi * d
    n_rings = np.ceil(max(0.0, top + d / 2) / step) + 2
    outer = sc.outer_rings * (2 * (w + h) + 2 * np.pi * sc.outer_offset_m) / (2 * sp)
    over = ((w + d) / sp + 1) * ((h + d) / max(d, sp) + 1) if sc.overhead else 0.0
    return float(n_rings * ring / sp + outer + over)


@dataclass
class ExplorationPath:
    """Waypoints in flight order; frames are rendered at waypoints with ``render`` set."""

    positions: np.ndarray  # (N, 3)
    render: np.ndarray  # (N,) bool
    kind: list[str]  # takeoff, low, ring, outer, overhead, descent, transit
    headings: np.ndarray  # (N,) degrees
    min_clearance_m: float = float("nan")
    length_m: float = 0.0

    @property
    def render_index(self) -> np.ndarray:
        return np.flatnonzero(self.render)


def rounded_rectangle(lo: np.ndarray, hi: np.ndarray, r: float, spacing: float) -> np.ndarray:
    """Points (n, 2) at most ``spacing`` apart along the box [lo, hi] offset by ``r``
    (counter-clockwise from the middle of the south side)."""
    w, h = hi[0] - lo[0], hi[1] - lo[1]
    cx = 0.5 * (lo[0] + hi[0])
    q = 0.5 * np.pi * r
    # (length, kind, a, b): lines from a to b; arcs (centre a, start angle b[0])
    segs = [(w / 2, "l", (cx, lo[1] - r), (hi[0], lo[1] - r)),
            (q, "a", (hi[0], lo[1]), (-np.pi / 2, 0)),
            (h, "l", (hi[0] + r, lo[1]), (hi[0] + r, hi[1])),
            (q, "a", (hi[0], hi[1]), (0.0, 0)),
            (w, "l", (hi[0], hi[1] + r), (lo[0], hi[1] + r)),
            (q, "a", (lo[0], hi[1]), (np.pi / 2, 0)),
            (h, "l", (lo[0] - r, hi[1]), (lo[0] - r, lo[1])),
            (q, "a", (lo[0], lo[1]), (np.pi, 0)),
            (w / 2, "l", (lo[0], lo[1] - r), (cx, lo[1] - r))]
    out = []
    for length, kind, a, b in segs:
        if length <= 0:
            continue
        # arcs are sampled at least every half radian so chords never cut a corner
        step = spacing if kind == "l" else min(spacing, 0.5 * r)
        n = max(1, int(np.ceil(length / step - 1e-9)))
        t = np.arange(n) / n
        if kind == "l":
            out.append(np.asarray(a) + (np.asarray(b) - np.asarray(a)) * t[:, None])
        else:
            ang = b[0] + t * (0.5 * np.pi)
            out.append(np.asarray(a) + r * np.stack([np.cos(ang), np.sin(ang)], axis=1))
    return np.concatenate(out)


def _heights(z0: float, z1: float, step: float) -> np.ndarray:
    if z1 <= z0:
        return np.array([z0])
    n = int(np.ceil((z1 - z0) / step - 1e-9)) + 1
    return np.linspace(z0, z1, n)


def _segments_points(p: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense samples along the polyline ``p`` -> (points, segment index of each)."""
    d = np.linalg.norm(np.diff(p, axis=0), axis=1)
    n = np.maximum(1, np.ceil(d / step).astype(int))
    seg = np.repeat(np.arange(len(d)), n)
    t = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    t = t / np.repeat(n, n)
    pts = p[seg] + (p[seg + 1] - p[seg]) * t[:, None]
    return np.concatenate([pts, p[-1:]]), np.concatenate([seg, [len(d) - 1]])


def _descent_bottoms(distance, xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, z_over: float,
                     z_low: float, clear: float, sc) -> np.ndarray:
    """Lowest height each vertical column from ``z_over`` reaches while keeping ``clear``
    from the mesh (inf: no descent — outside the footprint, disabled, or blocked at once)."""
    out = np.full(len(xy), np.inf)
    inside = (xy[:, 0] > lo[0]) & (xy[:, 0] < hi[0]) & (xy[:, 1] > lo[1]) & (xy[:, 1] < hi[1])
    if not sc.descend or not inside.any() or z_over <= z_low:
        return out
    # samples clear/2 apart cannot step over a surface unnoticed (distance is 1-Lipschitz)
    zs = np.arange(z_over, z_low - 1e-9, -max(sc.check_step_m, 0.5 * clear))
    cols = xy[inside]
    pts = np.concatenate([np.repeat(cols, len(zs), axis=0),
                          np.tile(zs, len(cols))[:, None]], axis=1)
    blocked = distance(pts).reshape(len(cols), len(zs)) < clear
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(zs))
    bottom = np.where(first == 0, np.inf, zs[np.maximum(first - 1, 0)])
    out[inside] = bottom
    return out


def thin_descents(xy: np.ndarray, bottoms: np.ndarray, levels: np.ndarray, top: float,
                  spacing: float | None) -> np.ndarray:
    """Which overhead nodes descend: every node with a level to fly (``spacing`` None), or,
    greedily in flight order, only nodes at least ``spacing`` from every descent kept."""
    below = levels[levels < top]
    # a column has a level to fly when the highest level below the roof line is at or
    # above its bottom (inf bottoms: no descent)
    cand = bottoms <= below.max() if len(below) else np.zeros(len(xy), bool)
    if spacing is None:
        return cand
    keep = np.zeros(len(xy), bool)
    kept: list[np.ndarray] = []
    for i in np.flatnonzero(cand):
        if not kept or np.min(np.hypot(*(np.array(kept) - xy[i]).T)) >= spacing - 1e-9:
            keep[i] = True
            kept.append(xy[i])
    return keep


def nominal_path(lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig, bottoms_fn,
                 spacing_scale: float = 1.0, airports: list | None = None) -> ExplorationPath:
    """The path's waypoints before the clearance check. ``bottoms_fn(xy, z_over, z_low,
    clear)`` gives the lowest height each overhead node's column reaches (inf: none);
    ``airports`` (default: the fleet's) the take-off spots."""
    sc, dr = cfg.scan, cfg.drone
    spacing, step = sc.spacing_m * spacing_scale, sc.ring_step_m * spacing_scale
    target = dr.safety_distance_m + sc.clearance_margin_m
    z_low = sc.low_pass_m if sc.low_pass_m is not None else max(dr.min_altitude_m, target)
    z_cap = dr.max_altitude_m
    top = float(hi[2])
    d = sc.standoff_m
    pos: list[np.ndarray] = []
    kind: list[str] = []
    render: list[bool] = []

    def add(p: np.ndarray, k: str, r: bool = True) -> None:
        p = np.atleast_2d(p)
        pos.append(p)
        kind.extend([k] * len(p))
        render.extend([r] * len(p))

    # the fleet takes off from its airports: scanning above each one observes its take-off
    # column and the ground around it, so routes can start there
    for ax, ay, az in [d.airport for d in cfg.fleet.drones] if airports is None else airports:
        zs = az + np.array([max(z_low - az, target), max(z_low - az, target) + step])
        add(np.column_stack([np.full(2, ax), np.full(2, ay), zs]), "takeoff")
    close = max(target + 0.7, 0.5 * d)
    if close < d:  # a closer low pass that looks up under eaves and overhangs
        xy = rounded_rectangle(lo[:2], hi[:2], close, spacing)
        add(np.column_stack([xy, np.full(len(xy), z_low)]), "low")
    ring_xy = rounded_rectangle(lo[:2], hi[:2], d, spacing)
    heights = _heights(z_low, min(top + 0.5 * d, z_cap), step)
    for z in heights:
        add(np.column_stack([ring_xy, np.full(len(ring_xy), z)]), "ring")
    z_over = min(top + d, z_cap)
    # the top outer ring flies at the photo stand-off above the roof, so the sky where the
    # planned cameras will fly gets observed as free space (the planner clamps its stand-off
    # to viewpoints.max_distance_m: no camera flies higher above the roof than that)
    d_photo = min(cfg.camera.distance_for_gsd(cfg.planning.gsd_m), cfg.viewpoints.max_distance_m)
    z_high = min(max(z_over, top + d_photo + dr.safety_distance_m), z_cap)
    if sc.outer_rings > 0 and sc.outer_offset_m > d:
        outer_xy = rounded_rectangle(lo[:2], hi[:2], sc.outer_offset_m, 2 * spacing)
        for z in np.linspace(z_high, max(z_low, 0.5 * top), sc.outer_rings):
            add(np.column_stack([outer_xy, np.full(len(outer_xy), z)]), "outer")
    if sc.overhead and z_over >= top + target:  # (not when max altitude is below the roof)
        lane = max(d, spacing)
        xs = np.arange(lo[0] - 0.5 * d, hi[0] + 0.5 * d + 1e-9, spacing)
        ys = np.arange(lo[1] - 0.5 * d, hi[1] + 0.5 * d + 1e-9, lane)
        add(np.array([xs[0], ys[0], z_over]), "transit", False)  # climb before flying in
        grid = [(x, y) for j, y in enumerate(ys) for x in (xs if j % 2 == 0 else xs[::-1])]
        bottoms = bottoms_fn(np.array(grid), z_over, z_low, target + sc.descent_clearance_m)
        all_levels = z_over - step * np.arange(1, int((z_over - z_low) / step) + 1)
        descends = thin_descents(np.array(grid), bottoms, all_levels, top,
                                 sc.descent_spacing_m)
        for (x, y), z_bottom, down in zip(grid, bottoms, descends, strict=True):
            add(np.array([x, y, z_over]), "overhead")
            levels = all_levels[(all_levels >= z_bottom) & (all_levels < top)]
            if down and len(levels):
                add(np.column_stack([np.full(len(levels), x), np.full(len(levels), y),
                                     levels]), "descent")
                add(np.array([x, y, z_over]), "transit", False)
    # a few mm off the round numbers the scenes are built on, so that no ray runs exactly
    # along a mesh edge (where float32 ray casting can slip between two triangles)
    jitter = 1e-3 * np.array([np.sqrt(2.0), np.sqrt(3.0), np.sqrt(5.0)])
    positions = np.concatenate(pos) + jitter
    length = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())
    return ExplorationPath(positions=positions, render=np.array(render), kind=kind,
                           headings=np.zeros(len(positions)), length_m=length)


def plan_path(geo: DepthRenderer, lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig,
              spacing_scale: float = 1.0) -> ExplorationPath:
    """Safe waypoints around the object box [lo, hi] of the mesh held by ``geo``."""
    sc, dr = cfg.scan, cfg.drone
    target = dr.safety_distance_m + sc.clearance_margin_m
    z_low = sc.low_pass_m if sc.low_pass_m is not None else max(dr.min_altitude_m, target)
    z_cap = dr.max_altitude_m

    def bottoms(xy: np.ndarray, z_over: float, z_low: float, clear: float) -> np.ndarray:
        return _descent_bottoms(geo.distance, xy, lo, hi, z_over, z_low, clear, sc)

    path = nominal_path(lo, hi, cfg, bottoms, spacing_scale)
    return make_safe(path, geo, cfg,
                     z_safe=min(max(float(hi[2]) + sc.standoff_m, z_low), z_cap))


def raster_bottoms(origin: np.ndarray, cell: float, height: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray):
    """A ``bottoms_fn`` for :func:`nominal_path` from a 2.5-D surface height raster (cell
    (i, j) covers origin + [i, i+1) x [j, j+1) cells): a column goes down to ``clear`` above
    the highest surface within ``clear`` of it, as the scan's distance-field test does."""
    from scipy import ndimage

    def bottoms(xy: np.ndarray, z_over: float, z_low: float, clear: float) -> np.ndarray:
        r = int(np.ceil(clear / cell))
        local = ndimage.maximum_filter(height, size=2 * r + 1, mode="nearest")
        ij = np.floor((xy - origin) / cell).astype(int)
        ij = np.clip(ij, 0, np.array(height.shape) - 1)
        z = np.maximum(local[ij[:, 0], ij[:, 1]] + clear, z_low)
        inside = np.all((xy > lo[:2]) & (xy < hi[:2]), axis=1)
        return np.where(inside & (z < z_over), z, np.inf)

    return bottoms


def estimate_path(lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig, bottoms_fn,
                  airports: list | None = None) -> ExplorationPath:
    """The nominal scan path (no clearance check) at the spacing the scan would fly: widened
    as :func:`skyplan.steps.scan.exploration_path` widens it to fit ``scan.max_poses``."""
    scale = max(1.0, float(np.sqrt(estimate_poses(lo, hi, cfg, 1.0) / cfg.scan.max_poses)))
    for _ in range(12):
        path = nominal_path(lo, hi, cfg, bottoms_fn, spacing_scale=scale, airports=airports)
        n = int(path.render.sum())
        if n <= cfg.scan.max_poses:
            break
        scale *= max(1.1, float(np.sqrt(n / cfg.scan.max_poses)))
    return path


def make_safe(path: ExplorationPath, geo: DepthRenderer, cfg: SkyplanConfig, z_safe: float
              ) -> ExplorationPath:
    """Push out or drop waypoints closer than safety + margin; detour over unsafe segments."""
    distance = geo.distance
    safety = cfg.drone.safety_distance_m
    target = safety + cfg.scan.clearance_margin_m
    p = path.positions.copy()
    keep = np.ones(len(p), bool)
    dist = distance(p)
    bad = dist < target
    if bad.any():
        c = geo.closest(p[bad])
        n = p[bad] - c
        ln = np.linalg.norm(n, axis=1)
        ok = ln > 1e-6
        moved = p[bad].copy()
        moved[ok] = c[ok] + n[ok] / ln[ok, None] * (target + 1e-3)
        p[np.flatnonzero(bad)] = moved
        keep &= distance(p) >= target
    p = p[keep]
    render = path.render[keep]
    kind = [k for k, m in zip(path.kind, keep, strict=True) if m]
    if len(p) < 2 or not render.any():
        raise SafetyError("no safe scan pose found around the scene", "scan path",
                          "lower drone.safety_distance_m or scan.clearance_margin_m")
    # dense segment check; detour over the top where a straight move would come too close.
    # Distance is 1-Lipschitz, so samples h apart with d - h/2 >= safety prove the segment.
    h = cfg.scan.check_step_m
    for _ in range(3):
        pts, seg = _segments_points(p, h)
        close = np.unique(seg[distance(pts) - 0.5 * h < safety])
        if not len(close):
            break
        new_p, new_r, new_k = [p[0]], [render[0]], [kind[0]]
        for i in range(1, len(p)):
            if i - 1 in set(close.tolist()):
                for q in (np.array([*p[i - 1][:2], z_safe]), np.array([*p[i][:2], z_safe])):
                    new_p.append(q)
                    new_r.append(False)
                    new_k.append("transit")
            new_p.append(p[i])
            new_r.append(render[i])
            new_k.append(kind[i])
        p, render, kind = np.array(new_p), np.array(new_r), new_k
    pts, seg = _segments_points(p, h)
    dd = distance(pts)
    if (dd - 0.5 * h).min() < safety:
        i = int(seg[int(np.argmin(dd))])
        raise SafetyError(f"scan path segment {i} comes {dd.min():.2f} m from the scene "
                          f"(safety distance {safety} m)", "scan path",
                          "increase scan.standoff_m or lower drone.safety_distance_m")
    # heading = direction of horizontal travel, carried over vertical moves
    v = np.gradient(p, axis=0)
    moving = np.hypot(v[:, 0], v[:, 1]) > 1e-6
    head = np.where(moving, heading_from_atan2(np.arctan2(v[:, 1], v[:, 0])), 0.0)
    idx = np.maximum.accumulate(np.where(moving, np.arange(len(p)), 0))
    head = head[idx]
    length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    return ExplorationPath(positions=p, render=render, kind=kind, headings=head,
                           min_clearance_m=float(dd.min()), length_m=length)
