"""Three-state planning grid from depth rays: occupied surface, carved free space, unknown rest.

- occupied: voxels that contain a sample of the fused surface, or come within a small margin
  of one (the fused surface's own error);
- weak: voxels that contain only surface below the extraction weight (far, noisy, grazing
  observations) or observed TSDF voxels behind a surface (tsdf < 0): they stop carving like
  occupied ones but stay unknown, never free;
- free: voxels a ray traversed before its hit, stopping a margin before the measured depth
  and before the first occupied voxel on the ray; rays without a return (depth 0, or beyond
  range) carve from the scanner's minimum range up to a configured range, stopping before the
  first voxel next to (26-neighbourhood) an occupied one; a ray only proves its own line
  free, so a voxel carved by no-return rays alone stays free only if its 6 face neighbours
  were carved too (a voxel grazed over an unfused surface keeps the solid below it unknown);
- unknown: everything else — never observed, the inside of solids, and the grid's border.

Carving is vectorised: per frame, a subsampled ray set is sampled at fixed steps in one
(rays, samples) array, the first blocking sample of each ray is found with ``argmax``, and the
free samples' flat voxel indices are scattered into a boolean grid.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN


class OccupancyGrid:
    """Axis-aligned grid of cubic voxels; ``origin`` is the centre of voxel (0, 0, 0)."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, voxel_size: float, border: int):
        self.voxel_size = float(voxel_size)
        lo = np.floor(np.asarray(lo, float) / voxel_size) - border
        hi = np.ceil(np.asarray(hi, float) / voxel_size) + border
        self.shape = tuple(int(n) for n in (hi - lo + 1))
        self.origin = lo * voxel_size
        self.border = int(border)
        self.occupied = np.zeros(self.shape, bool)
        self.free = np.zeros(self.shape, bool)
        self.free_nr = np.zeros(self.shape, bool)
        self.weak = np.zeros(self.shape, bool)
        self._blocker: np.ndarray | None = None
        self._blocker_wide: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def flat_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat voxel index of each point and a mask of points inside the grid."""
        idx = np.rint((np.asarray(points) - self.origin) / self.voxel_size).astype(np.int64)
        n = np.asarray(self.shape)
        inside = np.all((idx >= 0) & (idx < n), axis=-1)
        idx = np.clip(idx, 0, n - 1)
        flat = (idx[..., 0] * n[1] + idx[..., 1]) * n[2] + idx[..., 2]
        return flat, inside

    def mark_occupied(self, points: np.ndarray, weak: bool = False, margin: float = 0.0
                      ) -> None:
        """Mark the voxels within ``margin`` of ``points`` occupied (``weak``: blocking only).

        ``margin`` (< half a voxel) absorbs the fused surface's own error: a voxel that the
        true surface only clips is marked even if the fused points fall just outside it.
        """
        target = (self.weak if weak else self.occupied).reshape(-1)
        pts = np.asarray(points, float)
        m = min(float(margin), 0.49 * self.voxel_size)
        offsets = (np.array(np.meshgrid([-m, m], [-m, m], [-m, m])).reshape(3, -1).T
                   if m > 0 else np.zeros((1, 3)))
        for off in offsets:  # the corners of the margin cube reach every voxel it touches
            flat, inside = self.flat_index(pts + off)
            target[flat[inside]] = True
        self._blocker = self._blocker_wide = None

    def prepare(self) -> None:
        """Build the blocker masks now (before carving from several threads)."""
        self._blockers()

    def _blockers(self) -> tuple[np.ndarray, np.ndarray]:
        if self._blocker is None:
            block = self.occupied | self.weak
            self._blocker = block.reshape(-1)
            wide = ndimage.binary_dilation(block, np.ones((3, 3, 3), bool))
            self._blocker_wide = wide.reshape(-1)
        return self._blocker, self._blocker_wide  # type: ignore[return-value]

    def carve(self, origin: np.ndarray, dirs: np.ndarray, t0: np.ndarray, t1: np.ndarray,
              step: float, no_return: bool, max_samples: int = 1_000_000) -> None:
        """Mark free the voxels of samples origin + t*dir, t0 <= t <= t1, before any blocker.

        ``dirs`` are unit vectors (R, 3); samples up to ``t1`` must lie inside the grid (it is
        built around every ray's carve end), those beyond are ignored. The first blocking
        sample of a ray (an occupied voxel; for ``no_return`` rays, one next to an occupied
        voxel) stops it.
        """
        keep = t1 > t0
        dirs, t0, t1 = dirs[keep], t0[keep], t1[keep]
        if len(dirs) == 0:
            return
        block_flat = self._blockers()[1 if no_return else 0]
        free = (self.free_nr if no_return else self.free).reshape(-1)
        vs = self.voxel_size
        n = np.asarray(self.shape)
        o = ((np.asarray(origin, float) - self.origin) / vs + 0.5).astype(np.float32)
        dv = (dirs / vs).astype(np.float32)
        idt = np.int32 if self.size < 2**31 else np.int64
        stride = [idt(n[1] * n[2]), idt(n[2]), idt(1)]
        order = np.argsort(t1)  # similar lengths per chunk: fewer wasted samples
        dv, t0, t1 = dv[order], t0[order], t1[order]
        i0 = np.ceil(t0 / step).astype(np.int64)  # first and last sample index of each ray
        i1 = np.floor(t1 / step).astype(np.int64) + 1
        a = 0
        while a < len(dv):
            m = int(i1[min(len(dv) - 1, a + 255)])
            b = min(len(dv), a + max(256, max_samples // max(m, 1)))
            m = int(i1[b - 1])
            t = np.arange(m, dtype=np.float32) * np.float32(step)
            flat = (o[0] + t[None, :] * dv[a:b, 0:1]).astype(idt) * stride[0]
            for ax in (1, 2):
                flat += (o[ax] + t[None, :] * dv[a:b, ax:ax + 1]).astype(idt) * stride[ax]
            # samples past a ray's end may leave the grid: clip (they are never carved, and
            # a blocker seen there cannot stop an earlier sample)
            np.clip(flat, 0, self.size - 1, out=flat)
            blocked = block_flat[flat]
            first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), m)
            k = np.arange(m)[None, :]
            ok = (k >= i0[a:b, None]) & (k < np.minimum(i1[a:b], first)[:, None])
            free[flat[ok]] = True
            a = b

    def state(self) -> np.ndarray:
        """uint8 states; occupied wins over free; the outer ``border`` shell stays unknown."""
        st = np.full(self.shape, UNKNOWN, np.uint8)
        carved = self.free | self.free_nr
        free = self.free | (self.free_nr & ndimage.binary_erosion(
            carved, ndimage.generate_binary_structure(3, 1), border_value=0))
        st[free & ~self.weak] = FREE
        st[self.occupied] = OCCUPIED
        b = self.border
        inner = np.zeros(self.shape, bool)
        inner[b:-b, b:-b, b:-b] = True
        st[~inner & (st == FREE)] = UNKNOWN
        return st


def triangle_samples(vertices: np.ndarray, triangles: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle no farther than ~``spacing`` apart (barycentric grids)."""
    V = np.asarray(vertices, float)
    T = np.asarray(triangles, np.int64)
    if len(T) == 0:
        return V.copy()
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    edge = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                            np.linalg.norm(a - c, axis=1)]), axis=0)
    nsub = np.clip(np.ceil(edge / spacing), 1, 64).astype(int)
    out = [V]
    for n in np.unique(nsub[nsub > 1]):  # n = 1: the vertices themselves
        sel = nsub == n
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        m = (i + j) <= n
        wb, wc = (i[m] / n)[None, :, None], (j[m] / n)[None, :, None]
        A, B, C = a[sel][:, None], b[sel][:, None], c[sel][:, None]
        out.append((A + wb * (B - A) + wc * (C - A)).reshape(-1, 3))
    return np.concatenate(out)
