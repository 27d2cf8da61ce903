"""Partition of a site into blocks that each fit one drone flight (paper §4.2, Fig. 5a).

The site mesh is sampled by area into a coarse 2.5-D height raster (``blocks.raster_m``, the
highest sample per cell); the ground level is the raster's 25th percentile (a site is mostly
open ground, and a cell that caught only a slab's underside stays below it); cells higher
than ``blocks.building_min_height_m`` above the ground level are building, and
their 8-connected components are the buildings. The site rectangle is then bisected
recursively, always across its longer side: the cut goes through the free stretch (a street:
no building cell across the whole region) nearest to the cut that halves the region's
surface area, and only when no street exists does it cross buildings (each side then keeps
``blocks.overlap_m`` of the cut building in its crop). A region stops splitting when its
estimated stage-1 (exploration) flight and stage-2 (capture) flight per drone both fit the
drone's usable endurance, or when it is narrower than twice ``blocks.min_block_m``.

Stage times are estimated before any planning, from the raster alone: stage 1 is the length
of the scan's own nominal path (:func:`skyplan.geometry.explore.estimate_path`: rings, outer
rings, overhead grid, descents and their climbs, with the descent bottoms read from the
raster) around the buildings of the block's crop, at cruise speed; stage 2 from the surface
area over the area one photo adds at the working distance with the planned overlaps. Every
array is at raster resolution (metres), never at the blocks' voxel resolution.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from skyplan.config import SkyplanConfig
from skyplan.geometry.sampling import sample_mesh_area

SAMPLES_PER_CELL = 4.0


@dataclass
class SiteRaster:
    """Coarse facts of a site: height raster, building labels, area samples."""

    origin: np.ndarray  # (2,) xy of cell (0, 0)'s corner
    cell: float
    height: np.ndarray  # (nx, ny) max surface height per cell (ground level where empty)
    ground_z: float
    building: np.ndarray  # (nx, ny) int: 0 free, k > 0 building k
    area: np.ndarray  # (nx, ny) visible surface area (m²) per cell

    def cells(self, lo: np.ndarray, hi: np.ndarray) -> tuple[slice, slice]:
        a = np.floor((np.asarray(lo) - self.origin) / self.cell + 1e-9).astype(int)
        b = np.ceil((np.asarray(hi) - self.origin) / self.cell - 1e-9).astype(int)
        a = np.clip(a, 0, self.height.shape)
        b = np.clip(b, 0, self.height.shape)
        return slice(a[0], b[0]), slice(a[1], b[1])

    def cell_centres(self, axis: int, sl: slice) -> np.ndarray:
        return self.origin[axis] + (np.arange(sl.start, sl.stop) + 0.5) * self.cell


@dataclass
class Region:
    """One block: footprint rectangle [lo, hi) and its estimates."""

    lo: np.ndarray
    hi: np.ndarray
    stage1_s: float = 0.0
    stage2_s: float = 0.0
    buildings: list[int] = field(default_factory=list)
    cuts_building: bool = False
    fits: bool = True


def site_raster(vertices: np.ndarray, triangles: np.ndarray, visible: np.ndarray,
                cfg: SkyplanConfig, seed: int = 0) -> SiteRaster:
    """Height raster, building components and area raster of a site mesh (``visible``: the
    triangles that can be seen; the hidden slab undersides and rims are left out)."""
    bc = cfg.blocks
    v, t = np.asarray(vertices, float), np.asarray(triangles)[visible]
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    shape = np.maximum(1, np.ceil((hi - lo) / bc.raster_m).astype(int))
    p0 = v[t]
    area = 0.5 * np.linalg.norm(np.cross(p0[:, 1] - p0[:, 0], p0[:, 2] - p0[:, 0]), axis=1).sum()
    n = int(min(2e7, max(1000, SAMPLES_PER_CELL * area / bc.raster_m**2)))
    pts, _, _, per = sample_mesh_area(v, t, n, seed)
    # triangle vertices too, so thin tall features (columns, spires) are never missed
    pts = np.concatenate([pts, v[np.unique(t)]])
    ij = np.clip(((pts[:, :2] - lo) / bc.raster_m).astype(int), 0, shape - 1)
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    height = np.full(shape[0] * shape[1], -np.inf)
    np.maximum.at(height, flat, pts[:, 2])
    seen = np.isfinite(height)
    ground_z = float(np.percentile(height[seen], 25)) if seen.any() else 0.0
    height = np.where(seen, height, ground_z).reshape(shape)
    mask = height > ground_z + bc.building_min_height_m
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3), int))
    cell_area = np.bincount(flat[:n], minlength=height.size) * per
    return SiteRaster(origin=lo, cell=bc.raster_m, height=height, ground_z=ground_z,
                      building=labels, area=cell_area.reshape(shape))


def buildings_in(r: SiteRaster, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float]:
    """Ids of the buildings with a cell in [lo, hi), and the highest point there."""
    sx, sy = r.cells(lo, hi)
    lab = r.building[sx, sy]
    h = r.height[sx, sy]
    return np.unique(lab[lab > 0]), float(h.max()) if h.size else r.ground_z


def estimate_stages(r: SiteRaster, lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig
                    ) -> tuple[float, float]:
    """(stage-1 flight s, stage-2 flight s per capture drone) of the block [lo, hi)."""
    from skyplan.geometry.explore import estimate_path, raster_bottoms

    dr, pl = cfg.drone, cfg.planning
    # the block's scan flies around the structure of its crop (footprint + overlap margin)
    m = cfg.blocks.overlap_m
    sx, sy = r.cells(np.asarray(lo) - m, np.asarray(hi) + m)
    mask = r.building[sx, sy] > 0
    if mask.any():
        ii, jj = np.nonzero(mask)
        blo = np.array([r.origin[0] + (sx.start + ii.min()) * r.cell,
                        r.origin[1] + (sy.start + jj.min()) * r.cell, r.ground_z])
        bhi = np.array([r.origin[0] + (sx.start + ii.max() + 1) * r.cell,
                        r.origin[1] + (sy.start + jj.max() + 1) * r.cell,
                        float(r.height[sx, sy].max())])
        crop = r.height[sx, sy]
        origin = r.origin + np.array([sx.start, sy.start]) * r.cell
        # `skyplan blocks` moves the airports to the block's south edge, spread along it
        n_dr = len(cfg.fleet.drones)
        airports = [(lo[0] + (hi[0] - lo[0]) * (k + 1) / (n_dr + 1), lo[1], r.ground_z)
                    for k in range(n_dr)]
        path = estimate_path(blo, bhi, cfg, raster_bottoms(origin, r.cell, crop, blo, bhi),
                             airports)
        length = path.length_m
    else:
        length = 0.0
    t1 = length / dr.speed_mps + dr.takeoff_landing_s
    sx, sy = r.cells(lo, hi)
    area = float(r.area[sx, sy].sum())
    d = min(cfg.camera.distance_for_gsd(pl.gsd_m), cfg.viewpoints.max_distance_m)
    fw, fh = cfg.camera.footprint_m(d)
    per_photo = fw * (1 - pl.overlap_side) * fh * (1 - pl.overlap_front)
    photos = area / per_photo
    step = fh * (1 - pl.overlap_front)
    n = cfg.blocks.capture_drones or max(1, len(cfg.fleet.drones))
    t2 = photos * (dr.capture_s + step / dr.speed_mps) / n + dr.takeoff_landing_s
    return float(t1), float(t2)


def _cut(r: SiteRaster, lo: np.ndarray, hi: np.ndarray, axis: int, min_m: float
         ) -> tuple[float, bool]:
    """Where to cut [lo, hi) across ``axis``: (position, whether it crosses a building)."""
    sx, sy = r.cells(lo, hi)
    sl = (sx, sy)[axis]
    occupied = (r.building[sx, sy] > 0).any(axis=1 - axis)
    centres = r.cell_centres(axis, sl)
    cum = np.cumsum(r.area[sx, sy].sum(axis=1 - axis))
    half = np.searchsorted(cum, 0.5 * cum[-1]) if len(cum) and cum[-1] > 0 else len(centres) // 2
    target = float(centres[min(half, len(centres) - 1)]) if len(centres) else lo[axis]
    target = float(np.clip(target, lo[axis] + min_m, hi[axis] - min_m))
    # free runs (streets): centres of maximal runs of free columns, away from the edges
    free = ~occupied
    edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(int), [0]])))
    starts, stops = edges[::2], edges[1::2]
    cands = 0.5 * (centres[starts] - 0.5 * r.cell + centres[stops - 1] + 0.5 * r.cell)
    ok = (cands >= lo[axis] + min_m) & (cands <= hi[axis] - min_m)
    cands = cands[ok]
    if len(cands):
        return float(cands[np.argmin(np.abs(cands - target))]), False
    return target, True


def partition(r: SiteRaster, lo: np.ndarray, hi: np.ndarray, cfg: SkyplanConfig
              ) -> list[Region]:
    """Bisect the site [lo, hi) until every block's stage-1 and stage-2 flights fit."""
    usable = cfg.drone.usable_s
    min_m = cfg.blocks.min_block_m
    out: list[Region] = []
    stack = [(np.asarray(lo, float), np.asarray(hi, float), False)]
    while stack:
        a, b, crossed = stack.pop()
        t1, t2 = estimate_stages(r, a, b, cfg)
        fits = t1 <= usable and t2 <= usable
        axis = int(np.argmax(b - a))
        if fits or (b - a)[axis] < 2 * min_m:
            ids, _ = buildings_in(r, a, b)
            out.append(Region(lo=a, hi=b, stage1_s=t1, stage2_s=t2,
                              buildings=[int(i) for i in ids], cuts_building=crossed,
                              fits=bool(fits)))
            continue
        pos, cuts = _cut(r, a, b, axis, min_m)
        b1, a2 = b.copy(), a.copy()
        b1[axis], a2[axis] = pos, pos
        # push the upper half first so the lower-left half is finished first (pipeline order)
        stack.append((a2, b, crossed or cuts))
        stack.append((a, b1, crossed or cuts))
    return out
