"""`skyplan blocks`: cut a site into blocks, each an ordinary workspace (paper §4.2, Fig. 5a).

Reads the site workspace's ground-truth scene and config, partitions the site
(:mod:`skyplan.geometry.blocks`), and writes ``WS/blocks.json`` plus one workspace per block
under ``WS/blocks/<id>/``: the scene cropped to the block's footprint plus ``blocks.overlap_m``
(``WS/blocks/<id>/scene/``) and the site's configuration with the fleet's airports moved to
open ground at the block's south edge (``skyplan.yaml``), so every step runs on a block
unchanged. A block workspace whose scene and config are unchanged is left untouched (its
manifests stay fresh); block folders no longer in the partition are removed.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.blocks import BlockInfo, SiteBlocks, write_blocks
from skyplan.geometry.blocks import Region, SiteRaster, partition, site_raster
from skyplan.pipeline import record
from skyplan.workspace import Workspace, file_digest

STEP = "blocks"
AIRPORT_CLEARANCE_M = 6.0
EDGE_M = 3.0


@dataclass
class BlocksResult:
    blocks: SiteBlocks
    written: list[str]
    kept: list[str]


def _airports(r: SiteRaster, reg: Region, ids: list[str]) -> dict[str, tuple]:
    """Open ground spots spread along the block's south edge (one per drone)."""
    sx, sy = r.cells(reg.lo, reg.hi)
    free = r.building[sx, sy] == 0
    clear = ndimage.distance_transform_edt(np.pad(free, 1, constant_values=True))[1:-1, 1:-1]
    ii, jj = np.nonzero(np.ones_like(free))
    xy = np.column_stack([r.origin[0] + (sx.start + ii + 0.5) * r.cell,
                          r.origin[1] + (sy.start + jj + 0.5) * r.cell])
    # on the modelled ground, EDGE_M inside the site, clear of buildings
    site_lo = r.origin + EDGE_M
    site_hi = r.origin + np.array(r.height.shape) * r.cell - EDGE_M
    inside = np.all((xy >= site_lo) & (xy <= site_hi), axis=1)
    ok = (clear.ravel() * r.cell >= AIRPORT_CLEARANCE_M) & inside
    if not ok.any():
        ok = inside if inside.any() else np.ones(len(xy), bool)
        ok &= clear.ravel() >= clear.ravel()[ok].max()
    xy = xy[ok]
    w = reg.hi[0] - reg.lo[0]
    out = {}
    for k, drone in enumerate(ids):
        want = np.array([reg.lo[0] + w * (k + 1) / (len(ids) + 1), reg.lo[1]])
        best = xy[np.argmin(np.linalg.norm(xy - want, axis=1))]
        out[drone] = (round(float(best[0]), 2), round(float(best[1]), 2), round(r.ground_z, 3))
    return out


def block_config(cfg: SkyplanConfig, airports: dict[str, tuple],
                 target: tuple[float, float, float, float] | None = None) -> SkyplanConfig:
    """The site's config with each drone's airport at the block and, with ``target``, the
    block's footprint as the surface its plan covers (``viewpoints.target_bounds_xy``)."""
    blk = cfg.model_copy(deep=True)
    for d in blk.fleet.drones:
        d.airport = airports[d.id]
    if target is not None:
        blk.viewpoints.target_bounds_xy = target
    return blk


def target_bounds(reg_lo: np.ndarray, reg_hi: np.ndarray, c0: np.ndarray, c1: np.ndarray,
                  lo: np.ndarray, hi: np.ndarray) -> tuple[float, float, float, float]:
    """The block's footprint as the rectangle its plan covers: a side on the site's edge is
    opened past the crop (`SiteBlocks.owner` gives a point beyond the edge to that block)."""
    a = np.where(reg_lo <= lo + 1e-6, c0 - 1.0, reg_lo)
    b = np.where(reg_hi >= hi - 1e-6, c1 + 1.0, reg_hi)
    return tuple(round(float(x), 3) for x in (a[0], a[1], b[0], b[1]))  # as blocks.json


def _install(ws: Workspace, scene, cfg: SkyplanConfig) -> bool:
    """Create or refresh one block workspace; False when it was already identical."""
    from skyplan.config import save_config
    from skyplan.scenes import install_scene, scene_info

    text = save_config(cfg)
    if (ws.config_path.exists() and ws.config_path.read_text() == text and ws.gt_mesh.exists()
            and ws.scene_info.exists()
            and json.loads(ws.scene_info.read_text()) == json.loads(json.dumps(
                scene_info(scene)))):
        return False
    started = time.time()
    ws.root.mkdir(parents=True, exist_ok=True)
    install_scene(ws, scene)
    ws.save_config(cfg)
    record(ws, "init", cfg, started, extra={"scene": scene.name})
    return True


def run(ws: Workspace, cfg: SkyplanConfig | None = None) -> BlocksResult:
    """Partition the site of ``ws`` and write its block workspaces and ``WS/blocks.json``."""
    from skyplan.scenes import load_scene

    started = time.time()
    cfg = cfg or ws.load_config()
    if not cfg.fleet.drones:
        raise InputError("the fleet has no drone", str(ws.config_path), "add drones to fleet")
    scene = load_scene(ws)
    r = site_raster(scene.vertices, scene.triangles, scene.visible_mask(), cfg, cfg.seed)
    lo, hi = scene.bounds
    regions = partition(r, lo[:2], hi[:2], cfg)
    width = max(2, len(str(len(regions) - 1)))
    ids = [d.id for d in cfg.fleet.drones]
    infos, written, kept = [], [], []
    m = cfg.blocks.overlap_m
    for k, reg in enumerate(regions):
        bid = f"b{k:0{width}d}"
        c0, c1 = np.maximum(reg.lo - m, lo[:2] - 1.0), np.minimum(reg.hi + m, hi[:2] + 1.0)
        crop = scene.crop(c0, c1, f"{scene.name}-{bid}")
        if len(crop.triangles) == 0:
            raise InputError(f"block {bid} holds no part of the scene", str(ws.gt_mesh),
                             "check the scene")
        airports = _airports(r, reg, ids)
        bws = ws.block(bid)
        tb = target_bounds(reg.lo, reg.hi, c0, c1, lo[:2], hi[:2])
        (written if _install(bws, crop, block_config(cfg, airports, tb)) else kept).append(bid)
        infos.append(BlockInfo(id=bid, bounds_min=tuple(reg.lo), bounds_max=tuple(reg.hi),
                               crop_min=tuple(c0), crop_max=tuple(c1),
                               workspace=ws.rel(bws.root), buildings=len(reg.buildings),
                               cuts_building=reg.cuts_building, fits=reg.fits,
                               stage1_s=reg.stage1_s, stage2_s=reg.stage2_s, airports=airports,
                               n_triangles=len(crop.triangles)))
    if ws.blocks_dir.exists():
        for old in sorted(ws.blocks_dir.iterdir()):
            if old.is_dir() and old.name not in {b.id for b in infos}:
                shutil.rmtree(old)
    n_cap = cfg.blocks.capture_drones or len(cfg.fleet.drones)
    sb = SiteBlocks(blocks=infos, site={
        "bounds_min": [round(float(v), 3) for v in lo[:2]],
        "bounds_max": [round(float(v), 3) for v in hi[:2]],
        "ground_z": round(r.ground_z, 3), "buildings": int(r.building.max()),
        "scene_sha256": file_digest(ws.gt_mesh)},
        usable_endurance_s=cfg.drone.usable_s, capture_drones=n_cap, overlap_m=m)
    write_blocks(ws.blocks_index, sb)
    record(ws, STEP, cfg, started, outputs=[ws.blocks_index], extra={"blocks": len(infos)})
    return BlocksResult(blocks=sb, written=written, kept=kept)
