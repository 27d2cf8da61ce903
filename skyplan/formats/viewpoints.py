"""``WS/viewpoints.json`` (and its CSV twin ``WS/viewpoints.csv``).

Top level: ``format`` ("skyplan-viewpoints"), ``version`` (1), ``source`` (planner that made
them: "skyplan", "lawnmower", ...), ``camera`` {width_px, height_px, focal_mm, sensor_width_mm,
sensor_height_mm}, ``viewpoints``: list of {``id``, ``position`` [x, y, z] (local ENU, m),
``yaw_deg`` (heading, 0 = north, clockwise), ``pitch_deg`` (0 = horizon, -90 = nadir),
``target`` [x, y, z], ``distance_m``, ``gsd_m``, ``normal`` [x, y, z] or null}, and ``meta``
(free-form statistics of the step that wrote it).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skyplan.config import CameraConfig
from skyplan.errors import InputError
from skyplan.fileio import read_json, write_json, write_text
from skyplan.formats.fields import parsing, vec

FORMAT = "skyplan-viewpoints"
CSV_FIELDS = ["id", "x", "y", "z", "yaw_deg", "pitch_deg", "target_x", "target_y", "target_z",
              "distance_m", "gsd_m"]


@dataclass
class Viewpoint:
    id: int
    position: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float
    target: tuple[float, float, float]
    distance_m: float
    gsd_m: float
    normal: tuple[float, float, float] | None = None


@dataclass
class ViewpointSet:
    camera: CameraConfig
    viewpoints: list[Viewpoint]
    source: str = "skyplan"
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def positions(self) -> np.ndarray:
        return np.array([v.position for v in self.viewpoints], dtype=float).reshape(-1, 3)

    @property
    def ids(self) -> list[int]:
        return [v.id for v in self.viewpoints]

    def by_id(self) -> dict[int, Viewpoint]:
        return {v.id: v for v in self.viewpoints}


def _vec(v: Any) -> list[float] | None:
    return None if v is None else [round(float(x), 6) for x in v]


def viewpoints_to_dict(vs: ViewpointSet) -> dict[str, Any]:
    cam = vs.camera
    return {
        "format": FORMAT,
        "version": 1,
        "source": vs.source,
        "camera": {"width_px": cam.width_px, "height_px": cam.height_px,
                   "focal_mm": cam.focal_mm, "sensor_width_mm": cam.sensor_width_mm,
                   "sensor_height_mm": cam.sensor_height_mm},
        "viewpoints": [
            {"id": int(v.id), "position": _vec(v.position), "yaw_deg": round(float(v.yaw_deg), 4),
             "pitch_deg": round(float(v.pitch_deg), 4), "target": _vec(v.target),
             "distance_m": round(float(v.distance_m), 4), "gsd_m": float(v.gsd_m),
             "normal": _vec(v.normal)}
            for v in vs.viewpoints
        ],
        "meta": vs.meta,
    }


def viewpoints_from_dict(data: dict[str, Any], where: str = "viewpoints.json") -> ViewpointSet:
    if not isinstance(data, dict) or "viewpoints" not in data or "camera" not in data:
        raise InputError("not a viewpoints file (needs 'camera' and 'viewpoints')", where,
                         "rerun `skyplan viewpoints`")
    with parsing("viewpoints file", where, "rerun `skyplan viewpoints`"):
        cam = CameraConfig(**data["camera"])
        vps = []
        for i, v in enumerate(data["viewpoints"]):
            vp = Viewpoint(id=int(v["id"]), position=vec(v["position"], 3, "viewpoint position"),
                           yaw_deg=float(v["yaw_deg"]), pitch_deg=float(v["pitch_deg"]),
                           target=vec(v["target"], 3, "viewpoint target"),
                           distance_m=float(v["distance_m"]), gsd_m=float(v["gsd_m"]),
                           normal=None if v.get("normal") is None
                           else vec(v["normal"], 3, "viewpoint normal"))
            nums = [*vp.position, vp.yaw_deg, vp.pitch_deg, *vp.target, vp.distance_m]
            if not all(math.isfinite(x) for x in nums):
                raise InputError(f"viewpoint {vp.id} (entry {i}) has a non-finite value", where,
                                 "rerun `skyplan viewpoints`")
            vps.append(vp)
    ids = [v.id for v in vps]
    if len(set(ids)) != len(ids):
        raise InputError("duplicate viewpoint ids", where, "ids must be unique")
    return ViewpointSet(camera=cam, viewpoints=vps, source=str(data.get("source", "skyplan")),
                        meta=dict(data.get("meta", {})))


def write_viewpoints(json_path: str | Path, vs: ViewpointSet,
                     csv_path: str | Path | None = None) -> None:
    """Write the JSON (and optionally the CSV twin), each atomically."""
    write_json(json_path, viewpoints_to_dict(vs))
    if csv_path is not None:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_FIELDS)
        for v in vs.viewpoints:
            w.writerow([v.id, *(f"{x:.4f}" for x in v.position), f"{v.yaw_deg:.3f}",
                        f"{v.pitch_deg:.3f}", *(f"{x:.4f}" for x in v.target),
                        f"{v.distance_m:.4f}", f"{v.gsd_m:.6f}"])
        write_text(csv_path, buf.getvalue())


def read_viewpoints(path: str | Path) -> ViewpointSet:
    return viewpoints_from_dict(read_json(path, "viewpoints file"), str(path))
