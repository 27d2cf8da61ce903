"""Traditional survey flight patterns as camera poses (pure geometry, no files).

Grids follow QGroundControl's Survey: parallel flight lines over a rectangle, photos along
each line; the image *height* lies along the flight line (landscape camera, image up = heading),
so the photo spacing along a line is ``H (1 - front overlap)`` and the line spacing is
``W (1 - side overlap)``, with ``W x H`` the image footprint at the stand-off distance.
Every grid is laid out as a grid of *image centres* (targets) on the roof-top plane; each
camera sits at ``target - d * view_direction`` so the optical axis meets the roof plane at the
distance ``d`` that gives the target GSD, whatever the tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skyplan.geometry.angles import angles_from_direction, direction_from_angles


@dataclass
class PatternPoses:
    """Camera poses of one pattern, in flight order."""

    positions: np.ndarray  # (N, 3)
    headings: np.ndarray  # (N,) degrees, 0 = north, clockwise
    pitches: np.ndarray  # (N,) degrees, -90 = nadir
    aims: np.ndarray  # (N, 3) designed aim point on the optical axis
    groups: list[str] = field(default_factory=list)  # route name per pose ("nadir", ...)
    lines: np.ndarray | None = None  # (N,) flight-line index within its group
    params: dict = field(default_factory=dict)  # pattern parameters (for viewpoints.json meta)

    def __len__(self) -> int:
        return len(self.positions)

    @staticmethod
    def concat(parts: list[PatternPoses], params: dict) -> PatternPoses:
        return PatternPoses(
            positions=np.concatenate([p.positions for p in parts]).reshape(-1, 3),
            headings=np.concatenate([p.headings for p in parts]),
            pitches=np.concatenate([p.pitches for p in parts]),
            aims=np.concatenate([p.aims for p in parts]).reshape(-1, 3),
            groups=[g for p in parts for g in p.groups],
            lines=np.concatenate([p.lines for p in parts]),
            params=params,
        )


@dataclass
class GridLayout:
    """Image centres of one boustrophedon grid, in the 2D plane."""

    targets: np.ndarray  # (N, 2)
    line: np.ndarray  # (N,) line index
    forward: np.ndarray  # (N,) +1 flying along the heading, -1 flying back
    along_spacing_m: float
    line_spacing_m: float


def _axes(heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
    h = math.radians(heading_deg)
    u = np.array([math.sin(h), math.cos(h)])  # along the flight line
    v = np.array([math.cos(h), -math.sin(h)])  # to the right of it
    return u, v


def _centred(lo: float, hi: float, spacing: float) -> np.ndarray:
    """Positions from lo to hi, ``spacing`` apart, centred (at least one)."""
    n = max(1, int(math.ceil((hi - lo) / spacing - 1e-9)) + 1)
    mid = 0.5 * (lo + hi)
    return mid + (np.arange(n) - 0.5 * (n - 1)) * spacing


def grid_layout(lo: np.ndarray, hi: np.ndarray, heading_deg: float, along_spacing_m: float,
                line_spacing_m: float, extend_back_m: float = 0.0) -> GridLayout:
    """Grid of image centres covering the rectangle [lo, hi] (x, y) with lines along a heading.

    ``extend_back_m`` extends the area against the heading (oblique routes look forward, so
    their image centres must start before the area to see the facade facing them).
    """
    u, v = _axes(heading_deg)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    cu, cv = corners @ u, corners @ v
    us = _centred(cu.min() - extend_back_m, cu.max(), along_spacing_m)
    vs = _centred(cv.min(), cv.max(), line_spacing_m)
    pts, line, fwd = [], [], []
    for i, vv in enumerate(vs):
        order = us if i % 2 == 0 else us[::-1]
        pts.append(order[:, None] * u + vv * v)
        line.append(np.full(len(us), i))
        fwd.append(np.full(len(us), 1 if i % 2 == 0 else -1))
    return GridLayout(targets=np.concatenate(pts), line=np.concatenate(line),
                      forward=np.concatenate(fwd), along_spacing_m=float(along_spacing_m),
                      line_spacing_m=float(line_spacing_m))


def _grid_poses(layout: GridLayout, plane_z: float, distance_m: float, heading_deg: float,
                pitch_deg: float, follow_line: bool, group: str) -> PatternPoses:
    """Cameras looking at a grid's image centres from ``distance_m`` along the optical axis."""
    n = len(layout.targets)
    if follow_line:  # the drone (and camera) turns with the flight direction
        headings = np.where(layout.forward > 0, heading_deg, heading_deg + 180.0) % 360.0
    else:
        headings = np.full(n, heading_deg % 360.0)
    pitches = np.full(n, float(pitch_deg))
    dirs = direction_from_angles(headings, pitches)
    aims = np.column_stack([layout.targets, np.full(n, plane_z)])
    return PatternPoses(positions=aims - distance_m * dirs, headings=headings, pitches=pitches,
                        aims=aims, groups=[group] * n, lines=layout.line.copy())


def image_footprint(distance_m: float, sensor_w_mm: float, sensor_h_mm: float,
                    focal_mm: float) -> tuple[float, float]:
    """(W, H) of the image on a fronto-parallel plane at ``distance_m``."""
    return distance_m * sensor_w_mm / focal_mm, distance_m * sensor_h_mm / focal_mm


def lawnmower(lo, hi, top_z: float, distance_m: float, footprint_wh: tuple[float, float],
              overlap_front: float, overlap_side: float, heading_deg: float) -> PatternPoses:
    """Nadir grid at ``top_z + d`` (QGroundControl Survey)."""
    w, h = footprint_wh
    lay = grid_layout(lo, hi, heading_deg, h * (1 - overlap_front), w * (1 - overlap_side))
    p = _grid_poses(lay, top_z, distance_m, heading_deg, -90.0, True, "nadir")
    p.params = {"heading_deg": heading_deg, "along_spacing_m": lay.along_spacing_m,
                "line_spacing_m": lay.line_spacing_m, "altitude_m": top_z + distance_m}
    return p


def double_grid(lo, hi, top_z: float, distance_m: float, footprint_wh: tuple[float, float],
                overlap_front: float, overlap_side: float, heading_deg: float,
                tilt_deg: float) -> PatternPoses:
    """Two crossed grids, camera tilted forward by ``tilt_deg`` off nadir (Pix4Dcapture)."""
    w, h = footprint_wh
    parts = []
    for k, hd in enumerate((heading_deg, heading_deg + 90.0)):
        lay = grid_layout(lo, hi, hd, h * (1 - overlap_front), w * (1 - overlap_side))
        parts.append(_grid_poses(lay, top_z, distance_m, hd, -90.0 + tilt_deg, True,
                                 f"grid-{k + 1}"))
    return PatternPoses.concat(parts, {
        "heading_deg": heading_deg, "tilt_deg": tilt_deg,
        "along_spacing_m": h * (1 - overlap_front), "line_spacing_m": w * (1 - overlap_side),
        "altitude_m": top_z + distance_m * math.cos(math.radians(tilt_deg))})


def smart_oblique(lo, hi, top_z: float, ground_z: float, distance_m: float,
                  footprint_wh: tuple[float, float], overlap_front: float, overlap_side: float,
                  heading_deg: float, tilt_deg: float) -> PatternPoses:
    """One nadir route plus four oblique routes looking N, E, S, W (DJI smart oblique).

    Oblique routes fly lines along their look direction with the camera fixed on it; their
    area is extended against the look direction by ``(top - ground) tan(tilt)`` so the facade
    facing the camera is seen down to the ground (as DJI extends the oblique area).
    """
    w, h = footprint_wh
    nadir = lawnmower(lo, hi, top_z, distance_m, footprint_wh, overlap_front, overlap_side,
                      heading_deg)
    nadir.params = {}
    parts = [nadir]
    ext = (top_z - ground_z) * math.tan(math.radians(tilt_deg))
    for look, name in ((0.0, "N"), (90.0, "E"), (180.0, "S"), (270.0, "W")):
        lay = grid_layout(lo, hi, look, h * (1 - overlap_front), w * (1 - overlap_side),
                          extend_back_m=ext)
        parts.append(_grid_poses(lay, top_z, distance_m, look, -90.0 + tilt_deg, False,
                                 f"oblique-{name}"))
    return PatternPoses.concat(parts, {
        "heading_deg": heading_deg, "tilt_deg": tilt_deg,
        "along_spacing_m": h * (1 - overlap_front), "line_spacing_m": w * (1 - overlap_side),
        "nadir_altitude_m": top_z + distance_m,
        "oblique_altitude_m": top_z + distance_m * math.cos(math.radians(tilt_deg)),
        "oblique_extension_m": ext})


def orbit(center_xy, radii: list[float], heights: list[float], angle_step_deg: float,
          target_heights: list[float]) -> PatternPoses:
    """Circles (one per radius x height) with a fixed angle between images (Pix4D circular).

    The camera on ring (r, z) looks at the point of interest above the centre at the matching
    ``target_heights`` entry. Images start due south of the centre and go counter-clockwise.
    """
    n = max(1, int(round(360.0 / angle_step_deg)))
    ang = np.radians(-90.0 + np.arange(n) * (360.0 / n))
    parts = []
    ring = 0
    for r in radii:
        for z, zt in zip(heights, target_heights, strict=True):
            pos = np.column_stack([center_xy[0] + r * np.cos(ang), center_xy[1] + r * np.sin(ang),
                                   np.full(n, z)])
            aim = np.tile([center_xy[0], center_xy[1], zt], (n, 1))
            hd, pt = angles_from_direction(aim - pos)
            parts.append(PatternPoses(positions=pos, headings=np.asarray(hd),
                                      pitches=np.asarray(pt), aims=aim, groups=[f"ring-{ring}"] * n,
                                      lines=np.full(n, ring)))
            ring += 1
    return PatternPoses.concat(parts, {"radii_m": list(map(float, radii)),
                                       "heights_m": list(map(float, heights)),
                                       "target_heights_m": list(map(float, target_heights)),
                                       "angle_step_deg": 360.0 / n, "images_per_ring": n})
