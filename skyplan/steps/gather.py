"""`skyplan gather`: assemble a site's result from its planned blocks.

Each block maps its footprint plus the overlap margin but plans only its footprint
(`skyplan blocks` sets ``viewpoints.target_bounds_xy``; the margin is context: obstacles and
occluders). Every viewpoint of such a block is its own. A block planned without the bound (a
hand-edited config) plans the overlap too: its viewpoints belong to the one block whose
footprint holds their *target* (the surface point each looks at; footprints tile the site,
half-open, so every target has exactly one owner), and those owned by a neighbour are
dropped. The site result keeps each owned viewpoint once:

- ``WS/viewpoints.json``: every block's owned viewpoints with site ids (block order, then the
  block's own order); ``meta.origin[i]`` = [block, block viewpoint id] of site id i,
  ``meta.per_block`` the count per block;
- ``WS/routes.json``: every block's validated routes, one entry per block and drone
  (``id`` "<block>-<drone>"), the waypoints unchanged except that a viewpoint owned by another
  block becomes a transit point (no photo) and owned ones carry their site id — the flown
  path is exactly the validated one; ``meta.per_drone`` lists each drone's blocks in order;
- ``WS/missions/<block>/``: those routes exported per drone and sortie (as
  `export-missions` does), and ``WS/missions/index.json`` listing the files per drone and block.

Only validated blocks are gathered: a block whose ``validation.json`` does not vouch for its
current ``routes.json`` is refused.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, replace

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.blocks import read_blocks
from skyplan.formats.routes import DroneRoute, Routes, Sortie
from skyplan.formats.viewpoints import ViewpointSet
from skyplan.missions.export import write_missions
from skyplan.missions.plan import check_altitudes
from skyplan.pipeline import record
from skyplan.verdict import require_validated
from skyplan.workspace import Workspace, atomic_dir, write_json

STEP = "gather"


@dataclass
class GatherResult:
    blocks: int
    viewpoints: int
    planned: int  # viewpoints planned by all blocks (overlaps counted in each)
    photos: int


def owned(sb, k: int, vs: ViewpointSet, bcfg: SkyplanConfig) -> np.ndarray:
    """Which viewpoints of block ``k`` the site keeps: all of a block planned on its
    footprint (``viewpoints.target_bounds_xy``: no neighbour plans it; a view-graph bridge
    may aim past the footprint), else those whose target its footprint holds."""
    if bcfg.viewpoints.target_bounds_xy is not None:
        return np.ones(len(vs.viewpoints), bool)
    targets = np.array([v.target[:2] for v in vs.viewpoints], float).reshape(-1, 2)
    return sb.owner(targets) == k if len(targets) else np.zeros(0, bool)


def run(ws: Workspace, cfg: SkyplanConfig | None = None) -> GatherResult:
    """Write the site's viewpoints, routes and missions from its blocks."""
    started = time.time()
    cfg = cfg or ws.load_config()
    sb = read_blocks(ws.blocks_index)
    site_vps, origin, per_block = [], [], {}
    entries, per_drone = [], {}
    inputs, planned = [ws.blocks_index], 0
    exports = []
    for k, b in enumerate(sb.blocks):
        bws = ws.block(b.id)
        if not bws.routes.exists() or not bws.viewpoints.exists():
            raise InputError(f"block {b.id} is not planned yet", str(bws.routes),
                             "run `skyplan run WS --blocks --to export-missions` first")
        bcfg = bws.load_config()
        require_validated(bws, bcfg)
        routes, raw = bws.load_routes_bytes()
        check_altitudes(routes, bcfg)
        vs = bws.load_viewpoints()
        planned += len(vs.viewpoints)
        own = owned(sb, k, vs, bcfg)
        site_id = {}
        for v, mine in zip(vs.viewpoints, own, strict=True):
            if mine:
                site_id[v.id] = len(site_vps)
                origin.append([b.id, int(v.id)])
                site_vps.append(replace(v, id=len(site_vps)))
        per_block[b.id] = int(own.sum())
        drones = []
        for d in routes.drones:
            sorties = [Sortie(waypoints=[replace(w, viewpoint_id=site_id.get(w.viewpoint_id))
                                         for w in s.waypoints],
                              length_m=s.length_m, duration_s=s.duration_s) for s in d.sorties]
            drones.append(DroneRoute(id=d.id, airport=d.airport, sorties=sorties,
                                     battery_swap_s=d.battery_swap_s,
                                     initial_swap=d.initial_swap))
            entries.append(replace(drones[-1], id=f"{b.id}-{d.id}"))
            per_drone.setdefault(d.id, []).append(b.id)
        exports.append((b.id, bws, Routes(drones=drones, meta=routes.meta), raw, bcfg))
        inputs += [bws.routes, bws.validation, bws.viewpoints]
    cam = cfg.camera
    vs_site = ViewpointSet(camera=cam, viewpoints=site_vps, source="skyplan-site",
                           meta={"per_block": per_block, "origin": origin,
                                 "planned_in_blocks": planned})
    ws.save_viewpoints(vs_site)
    ws.save_routes(Routes(drones=entries, meta={
        "blocks": [b.id for b in sb.blocks], "per_drone": per_drone,
        "site_viewpoints": len(site_vps)}))
    photos = 0
    index = {"format": "skyplan-site-missions", "version": 1, "blocks": {}, "per_drone": {}}
    with atomic_dir(ws.missions_dir) as tmp:
        for bid, bws, routes, raw, bcfg in exports:
            res = write_missions(bws, routes, raw, bcfg, list(bcfg.export.formats), tmp / bid)
            photos += res.n_photos
            index["blocks"][bid] = {"photos": res.n_photos, "waypoints": res.n_waypoints,
                                    "routes_sha256": hashlib.sha256(raw).hexdigest()}
            for f in res.files:
                if f["drone"] is not None:
                    index["per_drone"].setdefault(f["drone"], []).append(
                        {"block": bid, "path": f"{bid}/{f['path']}", "format": f["format"],
                         "sortie": f["sortie"], "photos": f["photos"]})
        index["photos"] = photos
        write_json(Workspace.missions_index(tmp), index)
    record(ws, STEP, cfg, started, inputs=inputs,
           extra={"viewpoints": len(site_vps), "planned_in_blocks": planned})
    return GatherResult(blocks=len(sb.blocks), viewpoints=len(site_vps), planned=planned,
                        photos=photos)
