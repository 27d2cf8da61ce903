"""``WS/scan/``: depth frames with intrinsics and poses.

``frames.json``: ``format`` "skyplan-scan", ``version`` 1, ``depth_scale`` (stored units per
metre, 1000 = millimetres), ``max_depth_m``, ``frames``: list of {``index``, ``depth`` (path
relative to the scan folder), ``width``, ``height``, ``K`` 3x3 pinhole intrinsics,
``world_T_cam`` 4x4 (OpenCV camera, local ENU world), ``rig_pose`` (index of the scanning-ball
pose the frame was taken from, or null)}. Depth images are 16-bit PNGs of z-depth; 0 = no depth.

Optional members (version 1, backward compatible): ``no_return_value`` (raw PNG value, 65535,
of pixels whose ray hit nothing within ``max_depth_m`` — sky or too far — so the ray is
evidence of free space up to ``max_depth_m``; a 0 pixel is no information at all), and
``rig_poses`` (list of [x, y, z] positions of the scanning ball, in flight order; the flown
path is the polyline through them). Readers that know neither treat both kinds as no depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from skyplan.errors import InputError
from skyplan.fileio import read_json, write_json
from skyplan.formats.fields import describe, parsing

FORMAT = "skyplan-scan"
NO_RETURN = 65535  # raw value: no surface within max_depth_m along this pixel's ray


@dataclass
class DepthFrame:
    index: int
    depth_file: str
    width: int
    height: int
    K: np.ndarray
    world_T_cam: np.ndarray
    rig_pose: int | None = None


@dataclass
class ScanSet:
    root: Path
    frames: list[DepthFrame]
    depth_scale: float = 1000.0
    max_depth_m: float = 15.0
    no_return_value: int | None = None
    rig_poses: np.ndarray | None = None

    def depth_path(self, f: DepthFrame) -> Path:
        return self.root / f.depth_file

    def load_depth(self, f: DepthFrame) -> np.ndarray:
        """Metric z-depth (float32, metres; 0 where no depth) of a frame, checked."""
        return self.load_depth_and_no_return(f)[0]

    def load_depth_and_no_return(self, f: DepthFrame) -> tuple[np.ndarray, np.ndarray]:
        """(z-depth in metres with 0 = no depth, bool mask of no-return pixels) of a frame.

        No-return pixels (ray free up to ``max_depth_m``) have depth 0 in the first array.
        """
        raw = self._load_raw(f)
        if self.no_return_value is None:
            return raw.astype(np.float32) / np.float32(self.depth_scale), np.zeros(raw.shape, bool)
        free = raw == self.no_return_value
        depth = np.where(free, 0, raw).astype(np.float32) / np.float32(self.depth_scale)
        return depth, free

    def _load_raw(self, f: DepthFrame) -> np.ndarray:
        path = self.depth_path(f)
        try:
            raw = np.asarray(Image.open(path))
        except (OSError, ValueError) as err:
            raise InputError(f"unreadable depth image for frame {f.index} ({err})", str(path),
                             "re-export the frame or remove it from frames.json") from err
        if raw.shape != (f.height, f.width):
            raise InputError(f"frame {f.index}: depth image is {raw.shape[1]}x{raw.shape[0]} but "
                             f"intrinsics say {f.width}x{f.height}", str(path),
                             "fix the intrinsics or the image")
        return raw


def write_depth_png(path: str | Path, depth_m: np.ndarray, depth_scale: float = 1000.0,
                    no_return: np.ndarray | None = None) -> None:
    """Write metric depth as a 16-bit PNG (0 = no depth; ``no_return`` pixels = NO_RETURN)."""
    d = np.nan_to_num(np.asarray(depth_m, float), nan=0.0, posinf=0.0, neginf=0.0)
    raw = np.clip(np.rint(d * depth_scale), 0, NO_RETURN - 1).astype(np.uint16)
    if no_return is not None:
        raw[np.asarray(no_return, bool)] = NO_RETURN
    Image.fromarray(raw).save(path, compress_level=1)


def check_pose(T: np.ndarray, where: str) -> np.ndarray:
    """Validate a 4x4 rigid transform (finite, orthonormal rotation, det +1)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError("pose is not a finite 4x4 matrix", where, "fix the trajectory")
    R = T[:3, :3]
    if (np.abs(R @ R.T - np.eye(3)).max() > 1e-4 or abs(np.linalg.det(R) - 1) > 1e-4
            or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9):
        raise InputError("pose is not rigid (rotation not orthonormal)", where,
                         "fix the trajectory")
    return T


def write_scan_index(scan: ScanSet) -> None:
    """Write ``frames.json`` into ``scan.root`` (depth PNGs are written by the producer)."""
    data: dict[str, Any] = {
        "format": FORMAT, "version": 1, "depth_scale": scan.depth_scale,
        "max_depth_m": scan.max_depth_m,
        "frames": [{"index": f.index, "depth": f.depth_file, "width": f.width,
                    "height": f.height, "K": np.asarray(f.K).round(6).tolist(),
                    "world_T_cam": np.asarray(f.world_T_cam).round(9).tolist(),
                    "rig_pose": f.rig_pose} for f in scan.frames],
    }
    if scan.no_return_value is not None:
        data["no_return_value"] = int(scan.no_return_value)
    if scan.rig_poses is not None:
        data["rig_poses"] = np.asarray(scan.rig_poses, float).round(6).tolist()
    write_json(scan.root / "frames.json", data)


def read_scan(root: str | Path) -> ScanSet:
    """Read ``frames.json`` and check every frame's intrinsics and pose (not the pixels)."""
    root = Path(root)
    index = root / "frames.json"
    data = read_json(index, "scan index")
    if data.get("format") != FORMAT:
        raise InputError("not a skyplan scan index", str(index),
                         "run `skyplan scan` or `skyplan import-depth`")
    frames = []
    with parsing("scan index", str(index), "rerun `skyplan scan` or `skyplan import-depth`"):
        for i, fr in enumerate(data.get("frames", [])):
            frames.append(_read_frame(fr, i, f"{index}: frame {i}"))
    if not frames:
        raise InputError("scan has no frames", str(index), "rerun `skyplan scan`")
    nr = data.get("no_return_value")
    rig = data.get("rig_poses")
    with parsing("scan index", str(index), "rerun `skyplan scan` or `skyplan import-depth`"):
        return ScanSet(root=root, frames=frames,
                       depth_scale=float(data.get("depth_scale", 1000.0)),
                       max_depth_m=float(data.get("max_depth_m", 15.0)),
                       no_return_value=None if nr is None else int(nr),
                       rig_poses=None if rig is None else np.asarray(rig, float).reshape(-1, 3))


def _read_frame(fr: dict, i: int, where: str) -> DepthFrame:
    """One entry of ``frames``, with its intrinsics and pose checked."""
    where = f"{where.rsplit(': frame', 1)[0]}: frame {fr.get('index', i)}"
    try:
        K = np.asarray(fr["K"], dtype=float)
        w, h = int(fr["width"]), int(fr["height"])
        depth = str(fr["depth"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"malformed frame entry ({describe(err)})", where,
                         "fix frames.json") from err
    if (K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0
            or w <= 0 or h <= 0 or not (0 < K[0, 2] < w and 0 < K[1, 2] < h)):
        raise InputError(f"intrinsics do not match the {w}x{h} image", where,
                         "fix K, width and height")
    T = check_pose(fr["world_T_cam"], where)
    return DepthFrame(index=int(fr.get("index", i)), depth_file=depth, width=w, height=h, K=K,
                      world_T_cam=T, rig_pose=fr.get("rig_pose"))
