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

import json
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from skyplan.errors import InputError
from skyplan.fileio import read_json, write_text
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
            raw = read_depth_png(path)
        except (OSError, ValueError) as err:
            raise InputError(f"unreadable depth image for frame {f.index} ({err})", str(path),
                             "re-export the frame or remove it from frames.json") from err
        if raw.shape != (f.height, f.width):
            raise InputError(f"frame {f.index}: depth image is {raw.shape[1]}x{raw.shape[0]} but "
                             f"intrinsics say {f.width}x{f.height}", str(path),
                             "fix the intrinsics or the image")
        return raw


_PNG_SIG = b"\x89PNG\r\n\x1a\n"


def _chunk(tag: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + tag + data
            + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))


def png16_bytes(raw: np.ndarray) -> bytes:
    """A 16-bit greyscale PNG of ``raw`` (uint16, H x W): one IDAT, every row unfiltered,
    zlib level 1 (a scan writes ~10 000 small frames: PIL's adaptive filtering and save
    machinery cost twice this)."""
    a = np.asarray(raw, np.uint16)
    h, w = a.shape
    rows = np.zeros((h, 1 + 2 * w), np.uint8)  # filter byte 0, then big-endian samples
    rows[:, 1:] = a.astype(">u2").view(np.uint8).reshape(h, 2 * w)
    return (_PNG_SIG + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(rows.tobytes(), 1)) + _chunk(b"IEND", b""))


def _png16_fast(data: bytes) -> np.ndarray | None:
    """The pixels of a 16-bit greyscale, non-interlaced PNG whose rows are all unfiltered
    (what :func:`png16_bytes` writes), CRCs checked; None for any other PNG."""
    if data[:8] != _PNG_SIG or data[12:16] != b"IHDR":
        return None
    pos, idat, w = 8, [], None
    while pos + 12 <= len(data):
        n = struct.unpack(">I", data[pos:pos + 4])[0]
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        crc = data[pos + 8 + n:pos + 12 + n]
        if len(body) != n or len(crc) != 4 or zlib.crc32(tag + body) & 0xFFFFFFFF != \
                struct.unpack(">I", crc)[0]:
            return None
        if tag == b"IHDR":
            w, h, depth, colour, comp, filt, lace = struct.unpack(">IIBBBBB", body)
            if (depth, colour, comp, filt, lace) != (16, 0, 0, 0, 0):
                return None
        elif tag == b"IDAT":
            idat.append(body)
        elif tag == b"IEND":
            break
        elif not tag[:1].islower():  # an unknown critical chunk (PLTE, …)
            return None
        pos += 12 + n
    if w is None or tag != b"IEND":
        return None
    try:
        rows = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    except zlib.error:
        return None
    if rows.size != h * (1 + 2 * w):
        return None
    rows = rows.reshape(h, 1 + 2 * w)
    if rows[:, 0].any():
        return None
    return rows[:, 1:].copy().view(">u2").astype(np.uint16)


def read_depth_png(path: str | Path) -> np.ndarray:
    """The raw pixels of a depth image: the PNGs :func:`write_depth_png` writes are decoded
    directly, any other image (filtered rows, 8-bit, other formats, damage) by PIL."""
    with open(path, "rb") as fh:
        data = fh.read()
    raw = _png16_fast(data)
    return raw if raw is not None else np.asarray(Image.open(path))


def write_depth_png(path: str | Path, depth_m: np.ndarray, depth_scale: float = 1000.0,
                    no_return: np.ndarray | None = None) -> None:
    """Write metric depth as a 16-bit PNG (0 = no depth; ``no_return`` pixels = NO_RETURN)."""
    d = np.nan_to_num(np.asarray(depth_m, float), nan=0.0, posinf=0.0, neginf=0.0)
    raw = np.clip(np.rint(d * depth_scale), 0, NO_RETURN - 1).astype(np.uint16)
    if no_return is not None:
        raw[np.asarray(no_return, bool)] = NO_RETURN
    with open(path, "wb") as fh:
        fh.write(png16_bytes(raw))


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
    write_text(scan.root / "frames.json", _index_text(data))


def _index_text(data: dict[str, Any]) -> str:
    """JSON with one top-level member per line and each entry of a list member (a frame, a
    rig pose) on a line of its own, by the C encoder: the indented form of ``write_json``
    runs Python's encoder over every number (a second per 10 000 frames)."""
    def enc(v: Any) -> str:
        return json.dumps(v, allow_nan=False)

    parts = []
    for k, v in data.items():
        if isinstance(v, list) and v:
            v = "[\n  " + ",\n  ".join(enc(e) for e in v) + "\n ]"
        else:
            v = enc(v)
        parts.append(f" {enc(k)}: {v}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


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
