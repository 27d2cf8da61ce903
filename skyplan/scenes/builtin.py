"""The three built-in ground-truth scenes, each holding one of the paper's failure cases.

- ``pavilion``: a two-tier roof on square columns around a small kiosk; the lower roof
  overhangs the columns by 2 m (deep eaves that nadir and oblique grids miss).
- ``complex``: a scaled-down hotel-like block (44 m x 29 m) with two inner courtyards, a
  cantilevered gallery inside one, a ground-floor arcade under the upper floors, an entrance
  canopy and a taller wing with an overhanging roof.
- ``sculpture``: an irregular, twisted, lobed solid on a neck (undercuts everywhere) standing
  on a plinth.

All are metres, z up, ground top at z = 0, on a finite 0.5 m thick ground slab with a 15 m
margin, closed (every edge shared by two triangles) and labelled per triangle. The slab's
underside and rim, and the part of the sculpture sunk into its plinth, exist only to close
the solids: they are labelled ``base`` (``skyplan.scenes.HIDDEN_LABELS``), can never be
observed, and coverage and evaluation leave them out.
"""

from __future__ import annotations

import numpy as np

from skyplan.scenes.boxes import GROUND_THICKNESS_M, UP_EPS, Box, FaceInfo, mesh_boxes

GROUND_MARGIN_M = 15.0
MAX_CELL_M = 2.0


def _ground(lo: tuple[float, float], hi: tuple[float, float]) -> Box:
    m = GROUND_MARGIN_M
    return Box((lo[0] - m, lo[1] - m, -GROUND_THICKNESS_M), (hi[0] + m, hi[1] + m, 0.0), 0)


def pavilion() -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    names = ["ground", "roof", "facade", "eave_underside", "column", "base"]
    GROUND, ROOF, FACADE, EAVE, COLUMN, BASE = range(6)
    P_GROUND, P_COLUMN, P_KIOSK, P_ROOF, P_DRUM = range(5)
    boxes = [_ground((-6.2, -4.7), (6.2, 4.7))]
    for x in (-4.0, 0.0, 4.0):
        for y in (-2.5, 2.5):
            boxes.append(Box((x - 0.2, y - 0.2, 0.0), (x + 0.2, y + 0.2, 3.2), P_COLUMN))
    boxes += [
        Box((-1.5, -1.0, 0.0), (1.5, 1.0, 3.2), P_KIOSK),
        Box((-6.2, -4.7, 3.2), (6.2, 4.7, 3.6), P_ROOF),  # lower roof: 2 m eaves
        Box((-3.5, -2.3, 3.6), (3.5, 2.3, 4.6), P_DRUM),
        Box((-5.0, -3.8, 4.6), (5.0, 3.8, 4.9), P_ROOF),  # upper roof: 1.5 m eaves
        Box((-1.0, -0.8, 4.9), (1.0, 0.8, 5.6), P_DRUM),  # lantern
    ]

    def label(f: FaceInfo) -> np.ndarray:
        out = np.full(len(f.part), FACADE)
        up = (f.axis == 2) & (f.sign > 0)
        down = (f.axis == 2) & (f.sign < 0)
        out[up] = ROOF
        out[down & (f.center[:, 2] > UP_EPS)] = EAVE
        out[f.part == P_COLUMN] = COLUMN
        out[f.part == P_GROUND] = np.where(up[f.part == P_GROUND], GROUND, BASE)
        return out

    v, t, lab = mesh_boxes(boxes, MAX_CELL_M, label)
    return v, t, lab, names


COURTYARDS = (((-15.0, -8.0), (-3.0, 8.0)), ((3.0, -8.0), (15.0, 8.0)))


def complex_() -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    names = ["ground", "roof", "facade", "courtyard_facade", "overhang_underside", "column",
             "base"]
    GROUND, ROOF, FACADE, COURT, OVER, COLUMN, BASE = range(7)
    P_GROUND, P_BUILDING, P_COLUMN, P_SLAB = range(4)
    boxes = [_ground((-21.0, -14.0), (23.0, 15.0)),
             Box((-20.0, -14.0, 0.0), (20.0, 14.0, 9.0), P_BUILDING)]
    for (x0, y0), (x1, y1) in COURTYARDS:
        boxes.append(Box((x0, y0, 0.0), (x1, y1, 9.0), -1))
    boxes.append(Box((-17.0, -14.0, 0.0), (17.0, -11.0, 3.0), -1))  # ground-floor arcade
    for x in np.linspace(-13.0, 13.0, 5):
        boxes.append(Box((x - 0.25, -14.0, 0.0), (x + 0.25, -13.5, 3.0), P_COLUMN))
    boxes += [
        Box((20.0, -3.0, 3.0), (23.0, 3.0, 3.4), P_SLAB),  # entrance canopy
        Box((3.0, 6.5, 4.5), (15.0, 8.0, 4.8), P_SLAB),  # courtyard gallery
        Box((-20.0, 8.0, 9.0), (-8.0, 14.0, 15.0), P_BUILDING),  # tall wing
        Box((-21.0, 7.0, 15.0), (-7.0, 15.0, 15.4), P_SLAB),  # its overhanging roof
    ]

    def label(f: FaceInfo) -> np.ndarray:
        out = np.full(len(f.part), FACADE)
        side = f.axis != 2
        outside = f.center.copy()
        outside[np.arange(len(f.part)), f.axis] += 0.05 * f.sign
        in_court = np.zeros(len(f.part), bool)
        for (x0, y0), (x1, y1) in COURTYARDS:
            in_court |= ((outside[:, 0] > x0) & (outside[:, 0] < x1) & (outside[:, 1] > y0)
                         & (outside[:, 1] < y1) & (outside[:, 2] < 9.0))
        out[side & in_court] = COURT
        up = (f.axis == 2) & (f.sign > 0)
        out[up] = ROOF
        out[(f.axis == 2) & (f.sign < 0) & (f.center[:, 2] > UP_EPS)] = OVER
        out[f.part == P_COLUMN] = COLUMN
        out[f.part == P_GROUND] = np.where(up[f.part == P_GROUND], GROUND, BASE)
        return out

    v, t, lab = mesh_boxes(boxes, MAX_CELL_M, label)
    return v, t, lab, names


def _blob(seed: int = 7, resolution: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """A lobed, twisted, necked closed solid (unit-ish size), as (vertices, triangles)."""
    import open3d as o3d

    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=resolution)
    u = np.asarray(sphere.vertices)
    t = np.asarray(sphere.triangles).astype(np.int32)
    rng = np.random.default_rng(seed)
    omega = rng.normal(size=(7, 3))
    omega *= (rng.uniform(1.5, 4.0, 7) / np.linalg.norm(omega, axis=1))[:, None]
    phase = rng.uniform(0, 2 * np.pi, 7)
    amp = rng.uniform(0.08, 0.2, 7)
    r = np.maximum(0.4, 1.0 + (amp * np.sin(u @ omega.T + phase)).sum(axis=1))
    p = u * r[:, None]
    p[:, 2] *= 1.3
    zn = np.clip((p[:, 2] + 1.3) / 2.6, 0, 1)  # 0 at the bottom, 1 at the top
    neck = 0.3 + 0.7 * np.clip((zn - 0.02) / 0.35, 0, 1) ** 0.6
    twist = 1.2 * zn
    c, s = np.cos(twist), np.sin(twist)
    x, y = p[:, 0] * neck, p[:, 1] * neck
    p[:, 0], p[:, 1] = c * x - s * y, s * x + c * y
    return p, t


def sculpture() -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    names = ["ground", "plinth", "sculpture", "base"]
    GROUND, PLINTH, SCULPT, BASE = range(4)
    top = 0.8
    boxes = [_ground((-2.0, -2.0), (2.0, 2.0)),
             Box((-1.2, -1.2, 0.0), (1.2, 1.2, top), 1)]

    def label(f: FaceInfo) -> np.ndarray:
        up = (f.axis == 2) & (f.sign > 0)
        return np.where(f.part == 0, np.where(up, GROUND, BASE), PLINTH)

    bv, bt, blab = mesh_boxes(boxes, 1.0, label)
    sv, st = _blob()
    sv = sv * 1.0
    sv[:, 2] += top - sv[:, 2].min() - 0.05  # sink 5 cm into the plinth top
    v = np.concatenate([bv, sv])
    t = np.concatenate([bt, st + len(bv)]).astype(np.int32)
    sunk = sv[st].max(axis=1)[:, 2] < top  # inside the plinth: never visible
    lab = np.concatenate([blab, np.where(sunk, BASE, SCULPT)]).astype(np.int32)
    return v, t, lab, names


def district() -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The generated city district (see :mod:`skyplan.scenes.district`)."""
    from skyplan.scenes.district import district as make

    return make()


BUILTIN = {"pavilion": pavilion, "complex": complex_, "sculpture": sculpture,
           "district": district}
