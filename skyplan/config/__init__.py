"""Typed, validated configuration loaded from YAML.

The root :class:`SkyplanConfig` composes one section per concern. Unknown keys and
out-of-range values are rejected with a :class:`~skyplan.errors.ConfigError` naming the
key and the file. Presets are package data in ``skyplan/presets/`` (so an installed wheel has
them); a config file may start from a preset with ``preset: NAME`` (or a path) and override any
key. ``rig: NAME`` applies a drone + camera preset (``skyplan/presets/rigs/NAME.yaml``: the
camera, the drone type and the DJI enums that belong together) above the preset and below the
file's own keys.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, ValidationError

from skyplan.config.base import Section
from skyplan.config.baseline import BaselineConfig
from skyplan.config.capture import CaptureConfig
from skyplan.config.core import (
    CameraConfig,
    DroneConfig,
    FleetConfig,
    FleetDrone,
    GeoConfig,
    PlanningConfig,
    ScannerConfig,
)
from skyplan.config.evaluate import EvaluateConfig
from skyplan.config.explore import ExploreConfig
from skyplan.config.export import ExportConfig
from skyplan.config.fuse import FuseConfig
from skyplan.config.reconstruct import ReconstructConfig
from skyplan.config.routing import RoutingConfig
from skyplan.config.scan import ScanConfig
from skyplan.config.site import BlocksConfig, ScheduleConfig
from skyplan.config.viewpoints import ViewpointsConfig
from skyplan.errors import ConfigError

__all__ = [
    "SkyplanConfig",
    "CameraConfig",
    "ScannerConfig",
    "DroneConfig",
    "FleetConfig",
    "FleetDrone",
    "PlanningConfig",
    "GeoConfig",
    "load_config",
    "save_config",
    "config_from_dict",
    "with_overrides",
    "preset_path",
]

PRESET_DIR = Path(__file__).resolve().parents[1] / "presets"
RIG_DIR = PRESET_DIR / "rigs"


class SkyplanConfig(Section):
    """Every setting of a workspace."""

    rig: str | None = Field(None, description="drone + camera preset applied (see "
                                              "skyplan/presets/rigs/); its keys are filled in")
    seed: int = Field(0, ge=0, description="seed of every random choice")
    camera: CameraConfig = Field(default_factory=CameraConfig)
    scanner: ScannerConfig = Field(default_factory=ScannerConfig)
    drone: DroneConfig = Field(default_factory=DroneConfig)
    fleet: FleetConfig = Field(default_factory=FleetConfig)
    planning: PlanningConfig = Field(default_factory=PlanningConfig)
    geo: GeoConfig = Field(default_factory=GeoConfig)
    scan: ScanConfig = Field(default_factory=ScanConfig)
    explore: ExploreConfig = Field(default_factory=ExploreConfig)
    fuse: FuseConfig = Field(default_factory=FuseConfig)
    viewpoints: ViewpointsConfig = Field(default_factory=ViewpointsConfig)
    routing: RoutingConfig = Field(default_factory=RoutingConfig)
    export: ExportConfig = Field(default_factory=ExportConfig)
    capture: CaptureConfig = Field(default_factory=CaptureConfig)
    reconstruct: ReconstructConfig = Field(default_factory=ReconstructConfig)
    evaluate: EvaluateConfig = Field(default_factory=EvaluateConfig)
    baseline: BaselineConfig = Field(default_factory=BaselineConfig)
    blocks: BlocksConfig = Field(default_factory=BlocksConfig)
    schedule: ScheduleConfig = Field(default_factory=ScheduleConfig)

    def digest(self, *sections: str) -> str:
        """SHA-256 of the given sections (all when none), to tell stale step outputs; a
        dotted name (``routing.path_stride_voxels``) stands for one setting of a section."""
        data = self.model_dump(mode="json")
        if sections:
            data = {k: data[k.split(".")[0]][k.split(".")[1]] if "." in k else data[k]
                    for k in sorted(sections)}
        blob = json.dumps(data, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()


def preset_path(name: str) -> Path:
    """Path of a packaged preset by name (``default``, ...)."""
    return PRESET_DIR / f"{name}.yaml"


def rig_names() -> list[str]:
    """Names of the packaged drone + camera presets."""
    return sorted(p.stem for p in RIG_DIR.glob("*.yaml"))


def _rig(name: object, where: str) -> dict[str, Any]:
    path = RIG_DIR / f"{name}.yaml"
    if not isinstance(name, str) or not path.exists():
        raise ConfigError(f"unknown rig '{name}'", f"{where}: rig", f"use one of {rig_names()}")
    data = _read_yaml(path)
    data.pop("rig", None)
    return data


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, val in over.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], val)
        else:
            out[key] = val
    return out


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read config ({err.strerror})", str(path),
                          "check the path") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else str(path)
        raise ConfigError(f"invalid YAML ({getattr(err, 'problem', err)})", where,
                          "fix the YAML syntax") from err
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("top level must be a mapping of sections", str(path),
                          "see skyplan/presets/default.yaml")
    return data


def _resolve(path: Path, depth: int = 0) -> dict[str, Any]:
    data = _read_yaml(path)
    preset = data.pop("preset", None)
    rig = data.get("rig")
    if rig is not None:
        data = _deep_merge(_rig(rig, str(path)), data)
    if preset is None:
        return data
    if depth > 4:
        raise ConfigError("presets nest too deeply", str(path), "remove the preset cycle")
    base = Path(str(preset)) if str(preset).endswith((".yaml", ".yml")) else preset_path(preset)
    if not base.is_absolute() and not base.exists():
        base = path.parent / base
    if not base.exists():
        raise ConfigError(f"unknown preset '{preset}'", f"{path}: preset",
                          f"use one of {sorted(p.stem for p in PRESET_DIR.glob('*.yaml'))}")
    return _deep_merge(_resolve(base, depth + 1), data)


def config_from_dict(data: dict[str, Any], source: str = "<config>") -> SkyplanConfig:
    """Validate a plain mapping into a config, turning the first problem into one clear line.
    A ``rig`` fills in the keys the mapping does not set."""
    if data.get("rig") is not None:
        data = _deep_merge(_rig(data["rig"], source), data)
    try:
        return SkyplanConfig.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        key = ".".join(str(p) for p in first["loc"]) or "<root>"
        if first["type"] == "extra_forbidden":
            what = f"unknown key '{key}'"
            fix = "remove it or check the spelling (see skyplan/presets/default.yaml)"
        else:
            what = f"invalid value for '{key}': {first['msg']}"
            fix = "fix the value (see skyplan/presets/default.yaml for the allowed ranges)"
        raise ConfigError(what, source, fix) from err


def with_overrides(cfg: SkyplanConfig, values: dict[str, Any], source: str) -> SkyplanConfig:
    """A copy of ``cfg`` with dotted keys set (``{"planning.method": "normal"}``), validated
    like a file; ``source`` names the option in the error line."""
    data = cfg.model_dump(mode="json")
    for key, val in values.items():
        *path, last = key.split(".")
        node = data
        for p in path:
            node = node[p]
        node[last] = val
    return config_from_dict(data, source)


def load_config(path: str | Path | None = None, allow_empty: bool = True) -> SkyplanConfig:
    """Load a YAML config (defaults when ``path`` is None); a bare name that is no file is a
    packaged preset (``demo``, ``default``). An empty file means all defaults unless
    ``allow_empty`` is False (a workspace's ``skyplan.yaml`` always holds every key, so an
    empty one is damaged and refused)."""
    if path is None:
        return SkyplanConfig()
    path = Path(path)
    if not path.exists() and path.name == str(path) and preset_path(str(path)).exists():
        path = preset_path(str(path))
    data = _resolve(path)
    if not data and not allow_empty:
        raise ConfigError("workspace config is empty (it always lists every setting)",
                          str(path), "restore it, or re-create it with `skyplan init WS "
                          "--config FILE --force`")
    return config_from_dict(data, str(path))


def save_config(cfg: SkyplanConfig) -> str:
    """The resolved config as YAML text (every key, so the workspace is self-describing)."""
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
