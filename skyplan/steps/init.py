"""`skyplan init`: create a workspace folder with its resolved configuration."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from skyplan.config import SkyplanConfig, load_config
from skyplan.errors import InputError
from skyplan.workspace import Workspace


@dataclass
class InitResult:
    workspace: Path
    config: SkyplanConfig
    scene: str | None = None
    n_triangles: int = 0


def run(root: str | Path, config_file: str | Path | None = None, force: bool = False,
        scene: str | Path | None = None) -> InitResult:
    """Create ``root`` (or reuse an empty one) and save the resolved config into it.

    With ``scene`` (a built-in name or a mesh path) the ground truth is installed into
    ``WS/scene/``. Config and scene are both loaded and checked before anything is written,
    so a bad one leaves no workspace behind.
    """
    started = time.time()
    ws = Workspace(root)
    if ws.config_path.exists() and not force:
        raise InputError("workspace already exists", str(ws.root),
                         "use another folder, or --force to overwrite its configuration")
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError("exists and is not a folder", str(ws.root), "choose another path")
    cfg = load_config(config_file)
    sc = None
    if scene is not None:
        from skyplan.scenes import get_scene

        sc = get_scene(scene, seed=cfg.seed)
    created = not ws.root.exists()
    ws.root.mkdir(parents=True, exist_ok=True)
    try:
        outputs = [ws.config_path]
        if sc is not None:
            from skyplan.scenes import install_scene

            install_scene(ws, sc, seed=cfg.seed)
            outputs += [ws.gt_mesh, ws.gt_labels, ws.scene_info]
        ws.save_config(cfg)
        ws.write_manifest("init", cfg, (), [], outputs, started,
                          extra={"scene": sc.name if sc is not None else None})
    except BaseException:
        if created:
            import shutil

            shutil.rmtree(ws.root, ignore_errors=True)
        raise
    return InitResult(workspace=ws.root, config=cfg, scene=sc.name if sc else None,
                      n_triangles=len(sc.triangles) if sc else 0)
