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


def run(root: str | Path, config_file: str | Path | None = None, force: bool = False
        ) -> InitResult:
    """Create ``root`` (or reuse an empty one) and save the resolved config into it."""
    started = time.time()
    ws = Workspace(root)
    if ws.config_path.exists() and not force:
        raise InputError("workspace already exists", str(ws.root),
                         "use another folder, or --force to overwrite its configuration")
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError("exists and is not a folder", str(ws.root), "choose another path")
    cfg = load_config(config_file)
    ws.root.mkdir(parents=True, exist_ok=True)
    ws.save_config(cfg)
    ws.write_manifest("init", cfg, (), [], [ws.config_path], started)
    return InitResult(workspace=ws.root, config=cfg)
