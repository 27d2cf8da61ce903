"""`skyplan init`: create a workspace folder with its resolved configuration."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyplan.config import FleetConfig, FleetDrone, GeoConfig, SkyplanConfig, load_config
from skyplan.errors import InputError
from skyplan.pipeline import record
from skyplan.workspace import Workspace

AIRPORT_MARGIN_M = 8.0


def stock_fleet_beside(scene) -> FleetConfig:
    """The stock two-drone fleet with its airports on open ground at the scene's south corners.

    The stock airports (±25, −25) suit no scene in particular; a workspace created with a
    scene and the stock fleet gets airports ``AIRPORT_MARGIN_M`` beyond the structure's
    footprint (clamped inside the modelled ground, when the scene has one).
    """
    ground = {scene.label_names.index(n) for n in ("ground", "base") if n in scene.label_names}
    solid = ~np.isin(scene.labels, sorted(ground))
    tri = scene.triangles[solid] if solid.any() else scene.triangles
    pts = scene.vertices[np.unique(tri)]
    lo, hi = pts[:, :2].min(0), pts[:, :2].max(0)
    if "ground" in scene.label_names:  # stay on the modelled ground
        glo, ghi = scene.vertices[:, :2].min(0) + 3.0, scene.vertices[:, :2].max(0) - 3.0
    else:  # an imported mesh: open ground is assumed around it
        glo, ghi = np.full(2, -np.inf), np.full(2, np.inf)
    y = float(np.clip(lo[1] - AIRPORT_MARGIN_M, glo[1], ghi[1]))
    xs = np.clip([lo[0] - AIRPORT_MARGIN_M, hi[0] + AIRPORT_MARGIN_M], glo[0], ghi[0])
    drones = [FleetDrone(id=d.id, airport=(round(float(x), 2), round(y, 2), 0.0))
              for d, x in zip(FleetConfig().drones, xs, strict=True)]
    return FleetConfig(drones=drones)


@dataclass
class InitResult:
    workspace: Path
    config: SkyplanConfig
    scene: str | None = None
    n_triangles: int = 0
    georef: dict | None = None
    site: bool = False  # too big for one workspace: to be cut with `skyplan blocks`


def place_site(cfg: SkyplanConfig, georef: dict | None) -> None:
    """Set ``geo`` to a georeferenced scene's origin; and, when unset, the geoid undulation at
    the origin from PROJ's offline EGM96 grid (left unset without it), so AMSL heights (QGC
    home, KML) are known."""
    from skyplan.scenes.georef import undulation

    if georef and "origin" in georef:
        o = georef["origin"]
        cfg.geo = GeoConfig(lat_deg=o["lat_deg"], lon_deg=o["lon_deg"],
                            height_m=round(float(o["height_m"]), 4),
                            height_ref="amsl" if georef.get("heights") == "amsl"
                            else "ellipsoid")
    if cfg.export.geoid_undulation_m is None:
        n = undulation(cfg.geo.lat_deg, cfg.geo.lon_deg)
        cfg.export.geoid_undulation_m = None if n is None else round(n, 3)


def run(root: str | Path, config_file: str | Path | None = None, force: bool = False,
        scene: str | Path | None = None, crs: str | None = None, origin: str | None = None,
        heights: str = "amsl") -> InitResult:
    """Create ``root`` (or reuse an empty one) and save the resolved config into it.

    With ``scene`` (a built-in name, a mesh path or a CityJSON model) the ground truth is
    installed into ``WS/scene/``; ``crs`` (projected coordinates) or ``origin`` ("LAT,LON,ALT"
    of a local mesh) place it on the Earth and set ``geo`` (scenes/georef.py). Config and scene
    are both loaded and checked before anything is written, so a bad one leaves no workspace.
    """
    started = time.time()
    ws = Workspace(root)
    if ws.config_path.exists() and not force:
        raise InputError("workspace already exists", str(ws.root),
                         "use another folder, or --force to overwrite its configuration")
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError("exists and is not a folder", str(ws.root), "choose another path")
    cfg = load_config(config_file)
    if heights not in ("amsl", "ellipsoid"):
        raise InputError(f"unknown height reference '{heights}'", "--heights",
                         "use amsl or ellipsoid")
    sc = None
    if scene is None and (crs or origin):
        raise InputError("--crs / --origin place a scene", "--scene", "give --scene MESH too")
    if scene is not None:
        from skyplan.scenes import get_scene
        from skyplan.scenes.georef import parse_origin

        at = parse_origin(origin) if origin is not None else None
        sc = get_scene(scene, seed=cfg.seed, crs=crs, origin=at, heights=heights)
        if cfg.fleet == FleetConfig():
            cfg.fleet = stock_fleet_beside(sc)
    place_site(cfg, sc.georef if sc is not None else None)
    created = not ws.root.exists()
    ws.root.mkdir(parents=True, exist_ok=True)
    try:
        outputs = [ws.config_path]
        if sc is not None:
            from skyplan.scenes import install_scene

            install_scene(ws, sc, seed=cfg.seed)
            outputs += [ws.gt_mesh, ws.gt_labels, ws.scene_info]
        ws.save_config(cfg)
        record(ws, "init", cfg, started, outputs=outputs,
               extra={"scene": sc.name if sc is not None else None})
    except BaseException:
        if created:
            import shutil

            shutil.rmtree(ws.root, ignore_errors=True)
        raise
    from skyplan.sites import too_big

    return InitResult(workspace=ws.root, config=cfg, scene=sc.name if sc else None,
                      n_triangles=len(sc.triangles) if sc else 0,
                      site=sc is not None and too_big(*sc.object_bounds(), cfg),
                      georef=sc.georef if sc else None)
