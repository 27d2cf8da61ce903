"""``district``: a seeded, generated city district for the large-scale pipeline (paper §4).

The site is a grid of city blocks (``TILE_M`` each) separated by streets; every city block
holds one or two buildings drawn from six shapes: an eaved slab, a courtyard ring with a
cantilevered gallery, an L, a tower on a podium with an overhanging cap, an arcade block with
columns, and a pair of detached slabs. The built-in is 8 x 7 city blocks (800 m x 665 m,
0.53 km², 60+ buildings) from the fixed layout seed ``LAYOUT_SEED``; the ``seed`` of
:func:`skyplan.scenes.get_scene` only seeds the texture, as for every built-in.

Each city block is meshed on its own by :func:`~skyplan.scenes.boxes.mesh_boxes` (its ground
tile included), so the site mesh grows with the number of blocks, not with the product of
every building's grid lines; tiles meet along their slab rims, which are labelled ``base``
(hidden) like every slab rim. Labels match ``complex``: ground, roof, facade,
courtyard_facade, overhang_underside, column, base.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyplan.scenes.boxes import GROUND_THICKNESS_M, UP_EPS, Box, FaceInfo, mesh_boxes

LAYOUT_SEED = 2026
TILE_M = (100.0, 95.0)
STREET_MARGIN_M = 10.0  # free ground between a tile's edge and its buildings (streets 20 m)
MAX_CELL_M = 4.0
NAMES = ["ground", "roof", "facade", "courtyard_facade", "overhang_underside", "column", "base"]
GROUND, ROOF, FACADE, COURT, OVER, COLUMN, BASE = range(7)
P_GROUND, P_BUILDING, P_COLUMN, P_SLAB = range(4)
SHAPES = ("slab", "courtyard", "L", "tower", "arcade", "pair")


@dataclass
class Building:
    """One generated building: its shape, boxes and footprint (xy bounds, eaves included)."""

    shape: str
    boxes: list[Box]
    lo: tuple[float, float]
    hi: tuple[float, float]


@dataclass
class Tile:
    lo: tuple[float, float]
    hi: tuple[float, float]
    buildings: list[Building]
    courts: list[tuple[tuple[float, float], tuple[float, float], float]]  # (lo, hi, top z)


def _r(x: float) -> float:
    return round(float(x), 1)


def _slab(x0, y0, x1, y1, h, eave) -> list[Box]:
    return [Box((x0, y0, 0.0), (x1, y1, h), P_BUILDING),
            Box((x0 - eave, y0 - eave, h), (x1 + eave, y1 + eave, h + 0.4), P_SLAB)]


def _building(shape: str, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator,
              courts: list) -> list[Building]:
    """Buildings of ``shape`` inside the free rectangle [lo, hi] of a tile."""
    W, D = hi - lo
    u = lambda a, b: _r(rng.uniform(a, b))  # noqa: E731
    if shape == "pair":
        gap = u(10, 16)
        wa = _r((W - gap) * rng.uniform(0.4, 0.6))
        out = []
        for xa, xb in ((lo[0] + 2, lo[0] + wa), (lo[0] + wa + gap, hi[0] - 2)):
            d = u(0.5 * D, 0.9 * D)
            y0 = _r(lo[1] + rng.uniform(2, D - d))
            h, e = u(8, 24), u(1.0, 2.0)
            out.append(Building("pair", _slab(xa, y0, xb, y0 + d - 2, h, e),
                                (xa - e, y0 - e), (xb + e, y0 + d - 2 + e)))
        return out
    w, d = u(0.6 * W, 0.95 * W), u(0.6 * D, 0.95 * D)
    x0, y0 = _r(lo[0] + rng.uniform(2, W - w + 2)), _r(lo[1] + rng.uniform(2, D - d + 2))
    x0, y0 = min(x0, hi[0] - w - 2), min(y0, hi[1] - d - 2)
    x1, y1 = x0 + w, y0 + d
    fp = ((x0, y0), (x1, y1))
    if shape == "slab":
        h, e = u(8, 30), u(1.0, 2.5)
        return [Building(shape, _slab(x0, y0, x1, y1, h, e), (x0 - e, y0 - e), (x1 + e, y1 + e))]
    if shape == "courtyard":
        h, ring = u(9, 20), u(10, 13)
        c0, c1 = (x0 + ring, y0 + ring), (x1 - ring, y1 - ring)
        zg = _r(h / 2)
        boxes = [Box((x0, y0, 0.0), (x1, y1, h), P_BUILDING),
                 Box((c0[0], c0[1], 0.0), (c1[0], c1[1], h), -1),
                 Box((c0[0], c1[1] - 1.5, zg), (c1[0], c1[1], zg + 0.3), P_SLAB)]  # gallery
        courts.append((c0, c1, h))
        return [Building(shape, boxes, *fp)]
    if shape == "L":
        h1 = u(8, 18)
        h2 = h1 + u(4, 16)
        xa, ya = _r(x0 + w * rng.uniform(0.35, 0.5)), _r(y0 + d * rng.uniform(0.35, 0.5))
        boxes = [Box((x0, y0, 0.0), (x1, ya, h1), P_BUILDING),
                 Box((x0, y0, 0.0), (xa, y1, h2), P_BUILDING),
                 Box((x0 - 1.5, y0 - 1.5, h2), (xa + 1.5, y1 + 1.5, h2 + 0.4), P_SLAB)]
        return [Building(shape, boxes, (x0 - 1.5, y0 - 1.5), (x1, y1 + 1.5))]
    if shape == "tower":
        hp, ht = u(5, 8), u(30, 60)
        tw, td = u(15, min(25, w - 6)), u(15, min(25, d - 6))
        tx, ty = _r(x0 + rng.uniform(3, w - tw - 3)), _r(y0 + rng.uniform(3, d - td - 3))
        boxes = [Box((x0, y0, 0.0), (x1, y1, hp), P_BUILDING),
                 Box((tx, ty, hp), (tx + tw, ty + td, ht), P_BUILDING),
                 Box((tx - 1.5, ty - 1.5, ht), (tx + tw + 1.5, ty + td + 1.5, ht + 0.5), P_SLAB)]
        return [Building(shape, boxes, *fp)]
    # arcade: upper floors over a ground-floor arcade on the south side, on columns
    h, depth = u(10, 22), u(3.0, 5.0)
    boxes = [Box((x0, y0, 0.0), (x1, y1, h), P_BUILDING),
             Box((x0 + 3, y0, 0.0), (x1 - 3, y0 + depth, 3.5), -1)]
    for x in np.arange(x0 + 8, x1 - 6, 8.0):
        boxes.append(Box((_r(x) - 0.3, y0, 0.0), (_r(x) + 0.3, y0 + 0.6, 3.5), P_COLUMN))
    return [Building(shape, boxes, *fp)]


def layout(nx: int = 8, ny: int = 7, seed: int = LAYOUT_SEED) -> list[Tile]:
    """The district's city blocks, row by row from the south-west corner (centred on 0)."""
    rng = np.random.default_rng([seed, nx, ny])
    tx, ty = TILE_M
    ox, oy = -nx * tx / 2, -ny * ty / 2
    tiles = []
    for j in range(ny):
        for i in range(nx):
            lo = np.array([ox + i * tx, oy + j * ty])
            hi = lo + (tx, ty)
            # the first six tiles show every shape; then shapes are drawn at random
            k = len(tiles)
            shape = SHAPES[k] if k < len(SHAPES) else SHAPES[int(rng.integers(len(SHAPES)))]
            courts: list = []
            m = STREET_MARGIN_M
            bld = _building(shape, lo + m, hi - m, rng, courts)
            tiles.append(Tile((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])),
                              bld, courts))
    return tiles


def _label(courts):
    def label(f: FaceInfo) -> np.ndarray:
        out = np.full(len(f.part), FACADE)
        outside = f.center.copy()
        outside[np.arange(len(f.part)), f.axis] += 0.05 * f.sign
        in_court = np.zeros(len(f.part), bool)
        for (x0, y0), (x1, y1), top in courts:
            in_court |= ((outside[:, 0] > x0) & (outside[:, 0] < x1) & (outside[:, 1] > y0)
                         & (outside[:, 1] < y1) & (outside[:, 2] < top))
        out[(f.axis != 2) & in_court] = COURT
        up = (f.axis == 2) & (f.sign > 0)
        out[up] = ROOF
        out[(f.axis == 2) & (f.sign < 0) & (f.center[:, 2] > UP_EPS)] = OVER
        out[f.part == P_COLUMN] = COLUMN
        out[f.part == P_GROUND] = np.where(up[f.part == P_GROUND], GROUND, BASE)
        return out

    return label


def mesh_tiles(tiles: list[Tile]) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Mesh every tile (ground slab + its buildings) and concatenate them."""
    vs, ts, ls, n = [], [], [], 0
    for tile in tiles:
        boxes = [Box((*tile.lo, -GROUND_THICKNESS_M), (*tile.hi, 0.0), P_GROUND)]
        for b in tile.buildings:
            boxes += b.boxes
        v, t, lab = mesh_boxes(boxes, MAX_CELL_M, _label(tile.courts))
        vs.append(v)
        ts.append(t + n)
        ls.append(lab)
        n += len(v)
    return (np.concatenate(vs), np.concatenate(ts).astype(np.int32), np.concatenate(ls),
            list(NAMES))


def district(nx: int = 8, ny: int = 7, seed: int = LAYOUT_SEED):
    """The district mesh: (vertices, triangles, labels, label names)."""
    return mesh_tiles(layout(nx, ny, seed))
