"""Small generated sites for the block, schedule and Dask tests."""

from __future__ import annotations

from pathlib import Path

import yaml

from skyplan.scenes import Scene, install_scene
from skyplan.scenes.boxes import Box
from skyplan.scenes.district import NAMES, P_BUILDING, Building, Tile, layout, mesh_tiles
from skyplan.steps import init
from skyplan.workspace import Workspace


def district_scene(nx: int = 4, ny: int = 2) -> Scene:
    v, t, lab, names = mesh_tiles(layout(nx, ny))
    return Scene(name=f"district{nx}x{ny}", vertices=v, triangles=t, labels=lab,
                 label_names=names)


def tiny_site_scene(n: int = 2) -> Scene:
    """``n`` 20 m x 16 m city blocks in a row, each with one 5 m x 4 m x 3 m house."""
    tiles = []
    for i in range(n):
        x0 = -10.0 * n + 20.0 * i
        box = Box((x0 + 7.5, -2.0, 0.0), (x0 + 12.5, 2.0, 3.0), P_BUILDING)
        tiles.append(Tile((x0, -8.0), (x0 + 20.0, 8.0),
                          [Building("slab", [box], (x0 + 7.5, -2.0), (x0 + 12.5, 2.0))], []))
    v, t, lab, names = mesh_tiles(tiles)
    assert names == NAMES
    return Scene(name=f"tiny{n}", vertices=v, triangles=t, labels=lab, label_names=names)


TINY_CONFIG = {
    "planning": {"gsd_m": 0.004, "voxel_size_m": 0.25, "occupancy_voxel_m": 0.5},
    "scanner": {"face_resolution_px": 32},
    "scan": {"spacing_m": 6.0, "ring_step_m": 4.0, "outer_rings": 0, "descend": False,
             "max_poses": 60},
    "viewpoints": {"max_distance_m": 8.0, "coverage_samples": 1000, "repair_azimuths": 4,
                   "repair_cone_deg": [20.0], "repair_distance_factors": [1.0],
                   "pool_cone_views": 1, "pool_normal_views": 1},
    "drone": {"endurance_s": 400.0},
    "blocks": {"overlap_m": 4.0, "min_block_m": 10.0},
    "export": {"formats": ["qgc-plan", "kml"]},
}


def make_site(root: Path, scene: Scene, config: dict | None = None) -> Workspace:
    """A site workspace holding ``scene`` (config: a mapping merged over the defaults)."""
    root.mkdir(parents=True, exist_ok=True)
    cfg_file = root.parent / f"{root.name}.yaml"
    cfg_file.write_text(yaml.safe_dump(config or {}))
    init.run(root, cfg_file)
    ws = Workspace(root)
    install_scene(ws, scene)
    return ws
