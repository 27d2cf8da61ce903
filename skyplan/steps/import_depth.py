"""`skyplan import-depth`: real depth sequences into the ``WS/scan/`` form.

Layouts:

- ``tum`` (TUM RGB-D benchmark): ``depth.txt`` (``timestamp path`` per line), ``depth/*.png``
  (16-bit, 5000 units per metre), ``groundtruth.txt`` (``timestamp tx ty tz qx qy qz qw``,
  camera-to-world of the optical frame). Each depth image takes the ground-truth pose nearest
  in time (within ``max_dt``); intrinsics from ``--intrinsics``, else ``SRC/intrinsics.json``,
  else the Freiburg 1 defaults.
- ``open3d`` (Open3D / Redwood reconstruction layout): a PinholeCameraIntrinsic JSON
  (``width``, ``height``, column-major ``intrinsic_matrix``), a ``.log`` trajectory (per frame
  a line of three integers, then the 4x4 camera-to-world rows) and ``depth/*.png`` in sorted
  order (1000 units per metre).

Both camera frames are OpenCV already, so poses are stored unchanged as ``world_T_cam``.
Depths are converted to millimetre PNGs and cut to the scanner's range. Any bad input raises
one :class:`InputError` naming the file or frame, and ``WS/scan/`` is only replaced once every
frame has been converted.

``append=True`` adds the sequence to an earlier import (a second sortie, in the same world
frame): frame indices and file names continue after the last frame, the earlier frames are
kept byte for byte, and the manifest lists every sortie. Refused (:func:`check_appendable`)
when ``WS/scan/`` is not an unchanged import at the current scanner range, or when the
sequence is in it already.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from skyplan.config import SkyplanConfig
from skyplan.errors import InputError
from skyplan.formats.scan import (
    DepthFrame,
    ScanSet,
    check_pose,
    read_scan,
    write_depth_png,
    write_scan_index,
)
from skyplan.manifest import files_match
from skyplan.pipeline import TABLE, record
from skyplan.ui import track
from skyplan.workspace import Workspace, atomic_dir, file_digest

# TUM RGB-D Freiburg 1 depth camera (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/)
FREIBURG1 = {"width": 640, "height": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3}
TUM_DEPTH_SCALE = 5000.0
OPEN3D_DEPTH_SCALE = 1000.0
LAYOUTS = ("auto", "tum", "open3d")


@dataclass
class Intrinsics:
    width: int
    height: int
    K: np.ndarray
    source: str


@dataclass
class ImportResult:
    layout: str
    frames: int
    skipped: int
    valid_fraction: float
    beyond_range_fraction: float
    appended_to: int = 0  # frames already in scan/ (append)


def detect_layout(src: Path) -> str:
    if (src / "depth.txt").exists() or (src / "groundtruth.txt").exists():
        return "tum"
    if list(src.glob("*.log")):
        return "open3d"
    raise InputError("cannot tell the layout (no depth.txt/groundtruth.txt, no .log trajectory)",
                     str(src), "pass --layout tum|open3d or check the folder")


def read_intrinsics(path: Path) -> Intrinsics:
    """Open3D PinholeCameraIntrinsic JSON, or {width, height, fx, fy, cx, cy}."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"unreadable intrinsics ({err})", str(path),
                         "give a PinholeCameraIntrinsic JSON") from err
    try:
        w, h = int(data["width"]), int(data["height"])
        if "intrinsic_matrix" in data:
            K = np.asarray(data["intrinsic_matrix"], float).reshape(3, 3).T  # column-major
        else:
            K = np.array([[data["fx"], 0, data["cx"]], [0, data["fy"], data["cy"]], [0, 0, 1]],
                         float)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"malformed intrinsics ({err})", str(path),
                         "need width, height and intrinsic_matrix (or fx, fy, cx, cy)") from err
    return _checked(Intrinsics(w, h, K, str(path)))


def _checked(intr: Intrinsics) -> Intrinsics:
    K, w, h = intr.K, intr.width, intr.height
    if (w <= 0 or h <= 0 or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0
            or not (0 < K[0, 2] < w and 0 < K[1, 2] < h)):
        raise InputError(f"intrinsics do not fit a {w}x{h} image (fx={K[0, 0]:g}, fy={K[1, 1]:g},"
                         f" cx={K[0, 2]:g}, cy={K[1, 2]:g})", intr.source,
                         "fix the intrinsics or pass --intrinsics")
    return intr


def _rows(path: Path, what: str) -> list[tuple[int, list[str]]]:
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise InputError(f"cannot read {what} ({err.strerror})", str(path),
                         "check the dataset folder") from err
    return [(i + 1, ln.split()) for i, ln in enumerate(lines)
            if ln.strip() and not ln.lstrip().startswith("#")]


def _floats(parts: list[str], where: str, n: int) -> np.ndarray:
    try:
        vals = np.array([float(x) for x in parts[:n]])
    except ValueError as err:
        raise InputError(f"not a number ({err})", where, "fix the trajectory file") from err
    if len(vals) < n:
        raise InputError(f"expected {n} numbers, got {len(vals)}", where,
                         "fix the trajectory file")
    return vals


def quat_pose(t: np.ndarray, q: np.ndarray, where: str) -> np.ndarray:
    """4x4 pose from translation and quaternion (qx, qy, qz, qw), checked."""
    from scipy.spatial.transform import Rotation

    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InputError("pose is not finite (NaN or inf)", where, "fix the trajectory")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-2:
        raise InputError(f"pose is not rigid (quaternion norm {norm:.4g}, expected 1)", where,
                         "fix the trajectory")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
    T[:3, 3] = t
    return check_pose(T, where)


def tum_sequence(src: Path, max_dt: float) -> tuple[list[tuple[Path, np.ndarray, str]], int]:
    """[(depth file, world_T_cam, where)] of a TUM folder and the number of frames skipped."""
    depth_txt, gt_txt = src / "depth.txt", src / "groundtruth.txt"
    for p in (depth_txt, gt_txt):
        if not p.exists():
            raise InputError("missing file of the TUM layout", str(p),
                             "a TUM sequence needs depth.txt, groundtruth.txt and depth/")
    depth_rows = []
    for line, parts in _rows(depth_txt, "depth list"):
        where = f"{depth_txt}:{line}"
        if len(parts) < 2:
            raise InputError("expected 'timestamp filename'", where, "fix depth.txt")
        depth_rows.append((_floats(parts, where, 1)[0], src / parts[1], where))
    stamps, poses = [], []
    for line, parts in _rows(gt_txt, "trajectory"):
        where = f"{gt_txt}:{line}"
        v = _floats(parts, where, 8)
        stamps.append(v[0])
        poses.append((v[1:4], v[4:8], where))
    if not depth_rows or not stamps:
        raise InputError("empty depth list or trajectory", str(depth_txt if not depth_rows
                                                                else gt_txt),
                         "check the dataset")
    stamps_a = np.asarray(stamps)
    order = np.argsort(stamps_a)
    sorted_stamps = stamps_a[order]
    out, skipped = [], 0
    for ts, path, _where in depth_rows:
        k = np.searchsorted(sorted_stamps, ts)
        cand = [c for c in (k - 1, k) if 0 <= c < len(sorted_stamps)]
        best = min(cand, key=lambda c: abs(sorted_stamps[c] - ts))
        if abs(sorted_stamps[best] - ts) > max_dt:
            skipped += 1
            continue
        t, q, gwhere = poses[order[best]]
        out.append((path, quat_pose(t, q, gwhere), f"{path} (pose {gwhere})"))
    if not out:
        raise InputError(f"no depth image has a ground-truth pose within {max_dt} s", str(gt_txt),
                         "check the timestamps or raise --max-dt")
    return out, skipped


def read_log(path: Path) -> list[tuple[np.ndarray, str]]:
    """Open3D ``.log`` trajectory: [(camera-to-world 4x4, where)]."""
    rows = _rows(path, "trajectory")
    if len(rows) % 5:
        raise InputError(f"{len(rows)} lines is not a multiple of 5 (metadata + 4x4 per frame)",
                         str(path), "fix the .log trajectory")
    out = []
    for b in range(0, len(rows), 5):
        where = f"{path}:{rows[b][0]} (frame {b // 5})"
        T = np.stack([_floats(rows[b + r][1], f"{path}:{rows[b + r][0]}", 4) for r in range(1, 5)])
        out.append((check_pose(T, where), where))
    if not out:
        raise InputError("empty trajectory", str(path), "check the dataset")
    return out


def open3d_sequence(src: Path) -> list[tuple[Path, np.ndarray, str]]:
    logs = sorted(src.glob("*.log"))
    if len(logs) != 1:
        raise InputError(f"expected one .log trajectory, found {len(logs)}", str(src),
                         "keep exactly one .log file in the folder")
    traj = read_log(logs[0])
    depth_dir = src / "depth"
    files = sorted(depth_dir.glob("*.png")) if depth_dir.is_dir() else []
    if not files:
        raise InputError("no depth images (depth/*.png)", str(depth_dir),
                         "put the 16-bit depth PNGs in depth/")
    if len(files) != len(traj):
        raise InputError(f"{len(files)} depth images but {len(traj)} trajectory poses",
                         str(logs[0]), "give one pose per depth image, in sorted order")
    return [(f, T, f"{f} (pose {w})") for f, (T, w) in zip(files, traj, strict=True)]


def find_open3d_intrinsics(src: Path) -> Intrinsics:
    for name in ("intrinsic.json", "camera_intrinsic.json", "intrinsics.json"):
        if (src / name).exists():
            return read_intrinsics(src / name)
    for p in sorted(src.glob("*.json")):
        try:
            if "intrinsic_matrix" in json.loads(p.read_text()):
                return read_intrinsics(p)
        except (OSError, json.JSONDecodeError):
            continue
    raise InputError("no PinholeCameraIntrinsic JSON found", str(src),
                     "add intrinsic.json or pass --intrinsics")


def _read_depth_png(path: Path, intr: Intrinsics) -> np.ndarray:
    if not path.exists():
        raise InputError("missing depth image", str(path), "restore the file or fix the list")
    try:
        with Image.open(path) as im:
            raw = np.asarray(im)
    except (OSError, ValueError) as err:
        raise InputError(f"unreadable depth image ({err})", str(path),
                         "re-export it as a 16-bit PNG") from err
    if raw.ndim != 2:
        raise InputError(f"not a single-channel depth image (shape {raw.shape})", str(path),
                         "give 16-bit depth PNGs, not colour images")
    if raw.shape != (intr.height, intr.width):
        raise InputError(f"image is {raw.shape[1]}x{raw.shape[0]} but the intrinsics "
                         f"({intr.source}) are for {intr.width}x{intr.height}", str(path),
                         "pass the matching --intrinsics")
    return raw


def check_appendable(ws: Workspace, cfg: SkyplanConfig, traj_digest: str) -> tuple[ScanSet, dict]:
    """The earlier import ``--append`` adds to, and its manifest; else one InputError."""
    where = str(ws.scan_frames)
    if not ws.scan_frames.exists():
        raise InputError("--append: there is no scan to add to", where,
                         "import the first sequence without --append")
    owner, man = TABLE["scan"].provider(ws)
    if owner.name != "import-depth" or man is None:
        made = f"`skyplan {owner.name}`" if man is not None else "an unknown step"
        raise InputError(f"--append: scan/ was made by {made}, not imported; a simulated scan "
                         "is replaced whenever it is rerun and has its own world frame", where,
                         "import every sortie with import-depth (the first without --append)")
    if not files_match(ws, man, "outputs"):
        raise InputError("--append: scan/ differs from what import-depth wrote", where,
                         "import the first sequence again without --append")
    scan = read_scan(ws.scan_dir)
    if scan.depth_scale != 1000.0 or scan.max_depth_m != cfg.scanner.max_range_m:
        raise InputError(f"--append: scan/ was cut to {scan.max_depth_m:g} m, the scanner "
                         f"range is now {cfg.scanner.max_range_m:g} m", where,
                         "import the first sequence again without --append")
    for k, sortie in enumerate(_sorties(man)):
        if sortie.get("trajectory_sha256") == traj_digest:
            raise InputError(f"--append: this trajectory is in scan/ already (sortie {k + 1}, "
                             f"{sortie.get('source')})", where,
                             "append another sortie, or import without --append to start over")
    return scan, man


def _sorties(man: dict) -> list[dict]:
    keys = ("source", "layout", "trajectory_sha256", "frames", "skipped")
    return man.get("sorties") or [{k: man.get(k) for k in keys}]


def _keep(src: Path, dst: Path) -> None:
    """An earlier frame's PNG into the new scan folder (a hard link where the disk allows)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def read_source(src: Path, layout: str, intrinsics: str | Path | None,
                depth_scale: float | None, max_dt: float):
    """The sequence in ``src``: (layout, [(depth path, world_T_cam, where)], frames skipped,
    intrinsics, depth units per metre); bad arguments -> InputError."""
    if not src.is_dir():
        raise InputError("depth sequence folder not found", str(src), "check the path")
    if layout not in LAYOUTS:
        raise InputError(f"unknown layout '{layout}'", "--layout", f"use one of {LAYOUTS}")
    if layout == "auto":
        layout = detect_layout(src)
    if depth_scale is not None and not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"depth scale must be positive, got {depth_scale}", "--depth-scale",
                         "give units per metre (TUM 5000, Open3D 1000)")
    skipped = 0
    if layout == "tum":
        seq, skipped = tum_sequence(src, max_dt)
        if intrinsics is None and (src / "intrinsics.json").exists():
            intrinsics = src / "intrinsics.json"
        intr = (read_intrinsics(Path(intrinsics)) if intrinsics is not None
                else _checked(Intrinsics(FREIBURG1["width"], FREIBURG1["height"],
                                         np.array([[FREIBURG1["fx"], 0, FREIBURG1["cx"]],
                                                   [0, FREIBURG1["fy"], FREIBURG1["cy"]],
                                                   [0, 0, 1.0]]), "Freiburg 1 default")))
        scale = depth_scale or TUM_DEPTH_SCALE
    else:
        seq = open3d_sequence(src)
        intr = (read_intrinsics(Path(intrinsics)) if intrinsics is not None
                else find_open3d_intrinsics(src))
        scale = depth_scale or OPEN3D_DEPTH_SCALE
    return layout, seq, skipped, intr, scale


def run(ws: Workspace, src: str | Path, layout: str = "auto", intrinsics: str | Path | None = None,
        depth_scale: float | None = None, max_dt: float = 0.02, append: bool = False,
        cfg: SkyplanConfig | None = None) -> ImportResult:
    """Convert the depth sequence in ``src`` into ``WS/scan/`` (``append``: add it to the
    frames imported before)."""
    started = time.time()
    cfg = cfg or ws.load_config()
    src = Path(src)
    layout, seq, skipped, intr, scale = read_source(src, layout, intrinsics, depth_scale, max_dt)
    traj_file = src / "groundtruth.txt" if layout == "tum" else sorted(src.glob("*.log"))[0]
    traj_digest = file_digest(traj_file)
    earlier: list[DepthFrame] = []
    rig0 = np.zeros((0, 3))
    sorties: list[dict] = []
    if append:
        old, man = check_appendable(ws, cfg, traj_digest)
        earlier, sorties = old.frames, _sorties(man)
        rig0 = (old.rig_poses if old.rig_poses is not None
                else np.array([f.world_T_cam[:3, 3] for f in earlier]))
    first = max((f.index for f in earlier), default=-1) + 1
    taken = {f.depth_file for f in earlier}
    lo_r, hi_r = cfg.scanner.min_range_m, cfg.scanner.max_range_m
    frames: list[DepthFrame] = []
    n_valid = n_beyond = n_nonzero = 0
    with atomic_dir(ws.scan_dir) as tmp:
        (tmp / "depth").mkdir()
        for f in earlier:
            _keep(ws.scan_dir / f.depth_file, tmp / f.depth_file)
        for i, (path, T, _where) in enumerate(track(seq, "importing depth", total=len(seq))):
            raw = _read_depth_png(path, intr)
            d = raw.astype(np.float64) / scale
            nz = raw > 0
            keep = nz & (d >= lo_r) & (d <= hi_r)
            n_nonzero += int(nz.sum())
            n_valid += int(keep.sum())
            n_beyond += int((nz & (d > hi_r)).sum())
            name = f"depth/{first + i:06d}.png"
            if name in taken:  # an earlier frame under a name out of sequence
                raise InputError(f"--append: {name} is taken by an earlier frame",
                                 str(ws.scan_frames), "import the first sequence again")
            write_depth_png(tmp / name, np.where(keep, d, 0.0), 1000.0)
            frames.append(DepthFrame(index=first + i, depth_file=name, width=intr.width,
                                     height=intr.height, K=intr.K, world_T_cam=T,
                                     rig_pose=len(rig0) + i))
        if n_nonzero == 0:
            raise InputError("zero valid pixels in every frame", str(src),
                             "check that these are depth images (16-bit, 0 = no depth)")
        if n_valid == 0:
            first_file = seq[0][0]
            how = "beyond" if n_beyond else "outside"
            raise InputError(f"all depths are {how} the scanner range {lo_r}-{hi_r} m at depth "
                             f"scale {scale:g} units/m (first frame {first_file})", str(src),
                             "wrong depth scale? pass --depth-scale")
        rig = np.concatenate([rig0, [f.world_T_cam[:3, 3] for f in frames]])
        write_scan_index(ScanSet(root=tmp, frames=earlier + frames, depth_scale=1000.0,
                                 max_depth_m=hi_r, rig_poses=rig))
    total = len(frames) * intr.width * intr.height
    sortie = {"source": str(src.resolve()), "layout": layout, "trajectory_sha256": traj_digest,
              "frames": len(frames), "skipped": skipped, "first_index": first}
    record(ws, "import-depth", cfg, started,
           extra={**sortie, "frames": len(earlier) + len(frames),
                  "sorties": [*sorties, sortie]})
    return ImportResult(layout=layout, frames=len(frames), skipped=skipped,
                        valid_fraction=n_valid / total, beyond_range_fraction=n_beyond / total,
                        appended_to=len(earlier))
