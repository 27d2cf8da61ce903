"""Regenerate data/samples/: a small building mesh and a tiny TUM RGB-D depth sequence.

- ``gabled_house.obj``: a 14 m x 9 m house with a gable roof (0.8 m eaves) and a 14 m tower
  with a pyramid roof, as separate closed parts (like many real exported models), z up, set
  off the origin so that import has to re-centre it. Use it as ``--scene PATH``.
- ``tum_pavilion/``: 12 depth frames (80 x 60, TUM layout: depth.txt, groundtruth.txt with
  a denser trajectory, depth/*.png at 5000 units/m, intrinsics.json) of the built-in
  pavilion with the scanner's stereo noise, for ``skyplan import-depth``.

Deterministic: running it again rewrites the same files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skyplan.config import SkyplanConfig  # noqa: E402
from skyplan.formats.depth_datasets import write_intrinsics_json, write_tum_lists  # noqa: E402
from skyplan.geometry import stereo  # noqa: E402
from skyplan.geometry.angles import world_T_cam  # noqa: E402
from skyplan.geometry.raycast import DepthRenderer  # noqa: E402
from skyplan.scenes import get_scene  # noqa: E402

OUT = ROOT / "data" / "samples"


def hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed convex solid through ``points`` with outward-facing triangles."""
    h = ConvexHull(points)
    tris = h.simplices.copy()
    c = points.mean(axis=0)
    p = points[tris]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum("ij,ij->i", n, p[:, 0] - c) < 0
    tris[flip] = tris[flip][:, ::-1]
    return points, tris


def box(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])])


def house() -> list[tuple[np.ndarray, np.ndarray]]:
    e = 0.8  # eaves
    parts = [hull(box((0, 0, 0), (14, 9, 6))),
             hull(np.array([[-e, -e, 6], [14 + e, -e, 6], [-e, 9 + e, 6], [14 + e, 9 + e, 6],
                            [-e, 4.5, 9.5], [14 + e, 4.5, 9.5], [-e, -e, 5.7],
                            [14 + e, -e, 5.7], [-e, 9 + e, 5.7], [14 + e, 9 + e, 5.7]])),
             hull(box((14, 2.5, 0), (18, 6.5, 14))),
             hull(np.array([[13.7, 2.2, 14], [18.3, 2.2, 14], [13.7, 6.8, 14],
                            [18.3, 6.8, 14], [16, 4.5, 17.5]]))]
    return [(v + np.array([250.0, -120.0, 35.0]), t) for v, t in parts]


def write_obj(path: Path, parts) -> None:
    lines = ["# skyplan sample: gabled house with a tower (metres, z up)"]
    base = 1
    for k, (v, t) in enumerate(parts):
        lines.append(f"o part{k}")
        lines += [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in v]
        lines += [f"f {a + base} {b + base} {c + base}" for a, b, c in t]
        base += len(v)
    path.write_text("\n".join(lines) + "\n")


def tum_sequence(dst: Path, n: int = 12, w: int = 80, h: int = 60) -> None:
    cfg = SkyplanConfig()
    s = get_scene("pavilion")
    r = DepthRenderer(s.vertices, s.triangles)
    K = np.array([[62.0, 0, 40.0], [0, 62.0, 30.0], [0, 0, 1]])
    (dst / "depth").mkdir(parents=True, exist_ok=True)
    depth_lines, gt_lines = [], []
    rng = np.random.default_rng(0)
    for i in range(n):
        head = 360.0 * i / n
        a = np.radians(90 - head)
        pos = np.array([-9.0 * np.cos(a), -9.0 * np.sin(a), 2.5])
        T = world_T_cam(pos, head, -8.0)
        z, _ = r.render(K, T[None], w, h)
        d, _ = stereo.simulate(z[0], cfg.scanner, rng)
        d[d > 13.0] = 0
        ts = 1000.0 + i / 30.0
        name = f"depth/{ts:.6f}.png"
        Image.fromarray(np.rint(d * 5000).astype(np.uint16)).save(dst / name)
        depth_lines.append(f"{ts:.6f} {name}")
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        for dt in (-0.01, 0.0, 0.01):  # a denser trajectory than the depth stream
            t_ = T[:3, 3] + [5.0 * dt, 0.0, 0.0]  # 5 m/s sideways between the samples
            gt_lines.append(f"{ts + dt:.4f} " + " ".join(f"{x:.7f}" for x in (*t_, *q)))
    write_tum_lists(dst, depth_lines, gt_lines)
    write_intrinsics_json(dst / "intrinsics.json", K, w, h)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    write_obj(OUT / "gabled_house.obj", house())
    tum_sequence(OUT / "tum_pavilion")
    print("wrote", OUT)


if __name__ == "__main__":
    main()
