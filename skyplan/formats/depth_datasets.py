"""Writers of the public depth-dataset layouts that `skyplan import-depth` reads.

They export a ``WS/scan/`` set (or any frames with one shared pinhole K) as a TUM RGB-D or
an Open3D reconstruction sequence, for other tools and for round-trip tests. The matching
readers, with their input checks, are in :mod:`skyplan.steps.import_depth`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from skyplan.errors import InputError
from skyplan.formats.scan import ScanSet

TUM_DEPTH_SCALE = 5000.0
OPEN3D_DEPTH_SCALE = 1000.0


def _shared_K(scan: ScanSet) -> tuple[np.ndarray, int, int]:
    f0 = scan.frames[0]
    for f in scan.frames:
        if (f.width, f.height) != (f0.width, f0.height) or not np.allclose(f.K, f0.K):
            raise InputError(f"frame {f.index} has other intrinsics than frame {f0.index}",
                             str(scan.root), "these layouts hold one camera per sequence")
    return f0.K, f0.width, f0.height


def _png(path: Path, depth_m: np.ndarray, scale: float) -> None:
    raw = np.rint(np.nan_to_num(depth_m, nan=0.0, posinf=0.0) * scale)
    raw[(raw < 0) | (raw > 65535)] = 0  # too far for this depth scale: no depth
    Image.fromarray(raw.astype(np.uint16)).save(path)


def write_tum_lists(dst: Path, depth_lines: list[str], gt_lines: list[str]) -> None:
    """Write TUM's ``depth.txt`` and ``groundtruth.txt`` (with their comment headers)."""
    (dst / "depth.txt").write_text("# depth maps\n# timestamp filename\n"
                                   + "\n".join(depth_lines) + "\n")
    (dst / "groundtruth.txt").write_text("# ground truth trajectory\n"
                                         "# timestamp tx ty tz qx qy qz qw\n"
                                         + "\n".join(gt_lines) + "\n")


def write_tum(scan: ScanSet, dst: str | Path, rate_hz: float = 30.0) -> Path:
    """TUM RGB-D layout: depth/*.png (5000/m), depth.txt, groundtruth.txt, intrinsics.json
    (which `import-depth` picks up instead of the Freiburg 1 default).

    Depths beyond 65535 / 5000 = 13.1 m cannot be stored and become 0.
    """
    from scipy.spatial.transform import Rotation

    dst = Path(dst)
    (dst / "depth").mkdir(parents=True, exist_ok=True)
    K, w, h = _shared_K(scan)
    depth_lines, gt_lines = [], []
    for i, f in enumerate(scan.frames):
        ts = f"{i / rate_hz:.6f}"
        name = f"depth/{ts}.png"
        _png(dst / name, scan.load_depth(f), TUM_DEPTH_SCALE)
        depth_lines.append(f"{ts} {name}")
        q = Rotation.from_matrix(f.world_T_cam[:3, :3]).as_quat()  # x y z w
        t = f.world_T_cam[:3, 3]
        gt_lines.append(f"{ts} " + " ".join(f"{x:.9f}" for x in (*t, *q)))
    write_tum_lists(dst, depth_lines, gt_lines)
    write_intrinsics_json(dst / "intrinsics.json", K, w, h)
    return dst


def write_open3d(scan: ScanSet, dst: str | Path) -> Path:
    """Open3D layout: intrinsic.json, trajectory.log (camera-to-world), depth/*.png (1000/m)."""
    dst = Path(dst)
    (dst / "depth").mkdir(parents=True, exist_ok=True)
    K, w, h = _shared_K(scan)
    log = []
    for i, f in enumerate(scan.frames):
        _png(dst / "depth" / f"{i:06d}.png", scan.load_depth(f), OPEN3D_DEPTH_SCALE)
        log.append(f"{i} {i} {i + 1}")
        log += [" ".join(f"{x:.12g}" for x in row) for row in f.world_T_cam]
    (dst / "trajectory.log").write_text("\n".join(log) + "\n")
    write_intrinsics_json(dst / "intrinsic.json", K, w, h)
    return dst


def write_intrinsics_json(path: Path, K: np.ndarray, w: int, h: int) -> None:
    """Open3D PinholeCameraIntrinsic JSON (column-major intrinsic_matrix)."""
    path.write_text(json.dumps({"width": int(w), "height": int(h),
                                "intrinsic_matrix": np.asarray(K, float).T.ravel().tolist()},
                               indent=1) + "\n")
