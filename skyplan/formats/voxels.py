"""The planning occupancy grid with its Euclidean distance field (``WS/voxels/occupancy.npz``).

Arrays (C order, index ``[i, j, k]`` along x, y, z):

- ``state`` uint8: 0 unknown, 1 free, 2 occupied;
- ``esdf`` float32: distance in metres from each voxel centre to the nearest centre of an
  occupied *or unknown* voxel (0 at those) — planning treats unknown space as unsafe;
- ``origin`` float64 (3,): world position (local ENU, m) of the centre of voxel (0, 0, 0);
- ``voxel_size`` float64 scalar, in metres.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skyplan.errors import InputError
from skyplan.fileio import atomic_path, kept_reads, settled, stat_key
from skyplan.formats.fields import describe
from skyplan.geometry.edt import distance_to_false
from skyplan.geometry.trilinear import sample, segment_min

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
#: Voxels of the ESDF's distance to a point anywhere inside the nearest non-free voxel, at
#: worst: its corner lies half the voxel's diagonal from its centre.
CORNER = float(np.sqrt(3.0) / 2.0)


@dataclass
class VoxelMap:
    """Three-state occupancy grid plus distance field, with vectorised queries."""

    state: np.ndarray
    esdf: np.ndarray
    origin: np.ndarray
    voxel_size: float

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.state.shape)  # type: ignore[return-value]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space min and max corner of the grid."""
        lo = self.origin - 0.5 * self.voxel_size
        return lo, lo + np.asarray(self.shape) * self.voxel_size

    def centers(self, idx: np.ndarray) -> np.ndarray:
        """World positions of voxel indices (N, 3)."""
        return self.origin + np.asarray(idx, dtype=float) * self.voxel_size

    def to_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest voxel index (N, 3) of world points and a mask of those inside the grid."""
        idx = np.rint((np.asarray(points, float) - self.origin) / self.voxel_size).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=-1)
        return idx, inside

    def state_at(self, points: np.ndarray) -> np.ndarray:
        """State of the voxel containing each point; outside the grid is UNKNOWN."""
        pts = np.atleast_2d(points)
        idx, inside = self.to_index(pts)
        out = np.full(len(pts), UNKNOWN, dtype=np.uint8)
        i = idx[inside]
        out[inside] = self.state[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def distance_at(self, points: np.ndarray) -> np.ndarray:
        """Trilinear ESDF at world points (m); 0 outside the grid (unknown there)."""
        pts = np.atleast_2d(np.asarray(points, float))
        return sample(self.esdf, pts, self.origin, self.voxel_size)

    @property
    def margin(self) -> float:
        """Metres taken off the centre-to-centre ESDF so clearance bounds the distance to any
        point of a non-free voxel: half its diagonal."""
        return CORNER * self.voxel_size

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Conservative clearance (m) from occupied/unknown space: ESDF minus half a voxel's
        diagonal (a surface may pass through the corner of its voxel)."""
        return self.distance_at(points) - self.margin

    def segment_clearance(self, a: np.ndarray, b: np.ndarray, step: float | None = None
                          ) -> np.ndarray:
        """Minimum clearance along each segment a[i]→b[i], sampled densely (≤ step apart).

        Each segment's samples depend on its own ends and length only (never on the other
        segments of the call), so the planner and the validator measure the same number."""
        a = np.atleast_2d(np.asarray(a, float))
        b = np.atleast_2d(np.asarray(b, float))
        step = step or 0.25 * self.voxel_size
        length = np.linalg.norm(b - a, axis=1)
        n = np.maximum(2, np.ceil(length / step).astype(np.int64) + 1)
        return segment_min(self.esdf, a, b, n, self.origin, self.voxel_size, self.margin)

    def box_states(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """States of the voxels whose centres lie in the axis-aligned box [lo, hi] (flat array);
        a box reaching beyond the grid adds one UNKNOWN entry (outside is unknown)."""
        lo_i = np.ceil((np.asarray(lo, float) - self.origin) / self.voxel_size - 1e-9).astype(int)
        hi_i = np.floor((np.asarray(hi, float) - self.origin) / self.voxel_size + 1e-9).astype(int)
        shape = np.asarray(self.shape)
        outside = bool(np.any(lo_i < 0) or np.any(hi_i >= shape))
        a = np.clip(lo_i, 0, shape - 1)
        b = np.clip(hi_i, 0, shape - 1)
        if np.any(hi_i < lo_i) or np.any(hi_i < 0) or np.any(lo_i >= shape):
            sub = np.zeros(0, np.uint8)
        else:
            sub = self.state[a[0]:b[0] + 1, a[1]:b[1] + 1, a[2]:b[2] + 1].ravel()
        return np.concatenate([sub, [UNKNOWN]]).astype(np.uint8) if outside else sub


def esdf_from_state(state: np.ndarray, voxel_size: float) -> np.ndarray:
    """Euclidean distance (m) from every voxel centre to the nearest non-free voxel centre."""
    free = state == FREE
    if not free.any():
        return np.zeros(state.shape, dtype=np.float32)
    if free.all():
        raise InputError("occupancy grid has no occupied or unknown voxel", None,
                         "the grid must include its unknown border")
    return distance_to_false(free, voxel_size)


#: zlib level of ``occupancy.npz`` (numpy's ``savez_compressed`` takes 6: on a district
#: block's grid level 1 writes several times faster for a file a few per cent larger)
NPZ_LEVEL = 1


def write_voxel_map(path: str | Path, vm: VoxelMap) -> None:
    """Write ``occupancy.npz`` (atomically): the npz of ``np.savez_compressed`` (deflated
    members, fixed member timestamps, so equal maps give equal bytes) at zlib level
    :data:`NPZ_LEVEL`."""
    from numpy.lib import format as npy_format

    arrays = {"state": np.asarray(vm.state, np.uint8), "esdf": np.asarray(vm.esdf, np.float32),
              "origin": np.asarray(vm.origin, float), "voxel_size": np.float64(vm.voxel_size)}
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED,
                                                   compresslevel=NPZ_LEVEL) as zf:
        for name, arr in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                npy_format.write_array(fh, np.asanyarray(arr), allow_pickle=False)


#: the last map this process read: (path and stat key, map); see :func:`read_voxel_map`
_LAST: list = kept_reads([])


def read_voxel_map(path: str | Path) -> VoxelMap:
    """Read ``occupancy.npz`` written by :func:`write_voxel_map`.

    A block's chain reads the same map in five steps of one process (viewpoints, coverage,
    route, validate, export), ~1 s of inflating each on a district block: the last map read
    is kept and given again, with read-only arrays, while the file keeps its device, inode,
    size, mtime and ctime (and was last changed ≥ 2 s before it was read: see
    :func:`skyplan.fileio.file_digest`).
    """
    path = Path(path)
    if not path.exists():
        raise InputError("missing occupancy grid", str(path), "run `skyplan fuse` first")
    st = os.stat(path)
    key = (str(path.resolve()), stat_key(st))
    if _LAST and _LAST[0] == key:
        return _LAST[1]
    _LAST.clear()
    vm = _read_voxel_map(path)
    if settled([st]):
        for a in (vm.state, vm.esdf, vm.origin):
            a.flags.writeable = False
        _LAST[:] = [key, vm]
    return vm


def _read_voxel_map(path: Path) -> VoxelMap:
    fix = "rerun `skyplan fuse`"
    try:
        with np.load(path, allow_pickle=False) as z:
            vm = VoxelMap(state=z["state"], esdf=z["esdf"], origin=np.asarray(z["origin"], float),
                          voxel_size=float(z["voxel_size"]))
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile,
            zlib.error) as err:
        raise InputError(f"damaged occupancy grid ({describe(err)})", str(path), fix) from err
    if vm.state.ndim != 3 or vm.state.shape != vm.esdf.shape or vm.state.dtype != np.uint8:
        raise InputError("occupancy grid arrays disagree in shape or type", str(path), fix)
    if vm.origin.shape != (3,) or not np.all(np.isfinite(vm.origin)) or \
            not (np.isfinite(vm.voxel_size) and vm.voxel_size > 0):
        raise InputError("occupancy grid has a bad origin or voxel size", str(path), fix)
    if vm.state.size and (int(vm.state.max()) > OCCUPIED or not np.all(np.isfinite(vm.esdf))):
        raise InputError("occupancy grid holds unknown states or non-finite distances",
                         str(path), fix)
    return vm
