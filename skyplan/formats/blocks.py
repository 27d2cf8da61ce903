"""``WS/blocks.json``: the partition of a site into blocks (written by `skyplan blocks`).

Top level: ``format`` "skyplan-blocks", ``version`` 1, ``site`` {``bounds_min``,
``bounds_max`` [x, y], ``ground_z``, ``buildings``}, ``usable_endurance_s``,
``capture_drones``, ``overlap_m``, and ``blocks``: list in pipeline order of {``id``,
``footprint`` (closed polygon [[x, y], ...], counter-clockwise), ``bounds_min``,
``bounds_max`` [x, y] (the footprint's rectangle: a point belongs to the block when
``bounds_min <= p < bounds_max``), ``crop_min``, ``crop_max`` (the scene kept in the block's
workspace), ``workspace`` (relative path), ``buildings`` (number), ``cuts_building``,
``fits``, ``estimate`` {``stage1_s``, ``stage2_s``} (flight seconds, stage 2 per capture
drone), ``airports`` {drone id: [x, y, z]}, ``n_triangles``}.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skyplan.errors import InputError
from skyplan.fileio import read_json, write_json

FORMAT = "skyplan-blocks"


@dataclass
class BlockInfo:
    id: str
    bounds_min: tuple[float, float]
    bounds_max: tuple[float, float]
    crop_min: tuple[float, float]
    crop_max: tuple[float, float]
    workspace: str
    buildings: int
    cuts_building: bool
    fits: bool
    stage1_s: float
    stage2_s: float
    airports: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    n_triangles: int = 0

    @property
    def footprint(self) -> list[list[float]]:
        (x0, y0), (x1, y1) = self.bounds_min, self.bounds_max
        return [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]

    def owns(self, xy: np.ndarray) -> np.ndarray:
        """Which points (n, 2) lie in this block's footprint (half-open, so each in one block)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.all((xy >= self.bounds_min) & (xy < self.bounds_max), axis=1)


@dataclass
class SiteBlocks:
    blocks: list[BlockInfo]
    site: dict[str, Any]
    usable_endurance_s: float
    capture_drones: int
    overlap_m: float

    def owner(self, xy: np.ndarray) -> np.ndarray:
        """Index of the one block whose footprint holds each point (n, 2); points outside the
        site belong to the block nearest to them (the site's edge is clamped onto)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        lo = np.array(self.site["bounds_min"], float)
        hi = np.array(self.site["bounds_max"], float)
        q = np.clip(xy, lo, np.nextafter(hi, -np.inf))
        out = np.full(len(q), -1)
        for k, b in enumerate(self.blocks):
            out[b.owns(q) & (out < 0)] = k
        if np.any(out < 0):
            raise InputError("blocks.json footprints do not cover the site", "blocks.json",
                             "rerun `skyplan blocks WS`")
        return out

    def get(self, block_id: str) -> BlockInfo:
        for b in self.blocks:
            if b.id == block_id:
                return b
        raise InputError(f"no block '{block_id}'", "blocks.json",
                         f"use one of {[b.id for b in self.blocks]}")


def _r(x) -> float:
    return round(float(x), 3)


def write_blocks(path: str | Path, sb: SiteBlocks) -> None:
    write_json(path, {
        "format": FORMAT, "version": 1, "site": sb.site,
        "usable_endurance_s": _r(sb.usable_endurance_s), "capture_drones": sb.capture_drones,
        "overlap_m": _r(sb.overlap_m),
        "blocks": [{"id": b.id, "footprint": [[_r(x), _r(y)] for x, y in b.footprint],
                    "bounds_min": [_r(v) for v in b.bounds_min],
                    "bounds_max": [_r(v) for v in b.bounds_max],
                    "crop_min": [_r(v) for v in b.crop_min],
                    "crop_max": [_r(v) for v in b.crop_max], "workspace": b.workspace,
                    "buildings": int(b.buildings), "cuts_building": bool(b.cuts_building),
                    "fits": bool(b.fits),
                    "estimate": {"stage1_s": _r(b.stage1_s), "stage2_s": _r(b.stage2_s)},
                    "airports": {k: [_r(v) for v in a] for k, a in b.airports.items()},
                    "n_triangles": int(b.n_triangles)} for b in sb.blocks],
    })


def read_blocks(path: str | Path) -> SiteBlocks:
    data = read_json(path, "blocks file")
    try:
        if data.get("format") != FORMAT:
            raise ValueError(f"format is {data.get('format')!r}, not {FORMAT!r}")
        blocks = [BlockInfo(id=str(b["id"]), bounds_min=tuple(b["bounds_min"]),
                            bounds_max=tuple(b["bounds_max"]), crop_min=tuple(b["crop_min"]),
                            crop_max=tuple(b["crop_max"]), workspace=str(b["workspace"]),
                            buildings=int(b["buildings"]), cuts_building=bool(b["cuts_building"]),
                            fits=bool(b["fits"]), stage1_s=float(b["estimate"]["stage1_s"]),
                            stage2_s=float(b["estimate"]["stage2_s"]),
                            airports={k: tuple(v) for k, v in b.get("airports", {}).items()},
                            n_triangles=int(b.get("n_triangles", 0)))
                  for b in data["blocks"]]
        return SiteBlocks(blocks=blocks, site=dict(data["site"]),
                          usable_endurance_s=float(data["usable_endurance_s"]),
                          capture_drones=int(data["capture_drones"]),
                          overlap_m=float(data["overlap_m"]))
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise InputError(f"malformed blocks file ({err})", str(path),
                         "rerun `skyplan blocks WS`") from err
