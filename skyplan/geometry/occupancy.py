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

Carving is compiled (numba, parallel over rays): each ray of a subsampled ray set is marched
at fixed steps from its origin, stops at its first blocking sample, and marks its samples'
voxels. What a sample reads and writes is one byte per voxel (its blocking and free bits
together: one memory access per new voxel, where separate blocker and free grids took two).
"""

from __future__ import annotations

import numpy as np

from skyplan.formats.voxels import FREE, OCCUPIED, UNKNOWN
from skyplan.geometry.edt import dilate26
from skyplan.geometry.jit import nb


@nb.njit(cache=True)
def _corner_index(x, o, vs, n):
    """Nearest voxel index of coordinate x, or -1 outside the axis."""
    c = np.int64(np.rint((x - o) / vs))
    return c if 0 <= c < n else -1


@nb.njit(parallel=True, cache=True)
def _mark_cubes(pts, m, origin, vs, target):
    """Set the voxels (nearest centre) of the 8 corners p +- m of every point's cube."""
    n0, n1, n2 = target.shape
    for i in nb.prange(pts.shape[0]):
        x0 = _corner_index(pts[i, 0] + -m, origin[0], vs, n0)
        x1 = _corner_index(pts[i, 0] + m, origin[0], vs, n0)
        y0 = _corner_index(pts[i, 1] + -m, origin[1], vs, n1)
        y1 = _corner_index(pts[i, 1] + m, origin[1], vs, n1)
        z0 = _corner_index(pts[i, 2] + -m, origin[2], vs, n2)
        z1 = _corner_index(pts[i, 2] + m, origin[2], vs, n2)
        for x in (x0, x1):
            for y in (y0, y1):
                for z in (z0, z1):
                    if x >= 0 and y >= 0 and z >= 0:
                        target[x, y, z] = True


@nb.njit(cache=True)
def _mark_point(x, y, z, m, origin, vs, target):
    n0, n1, n2 = target.shape
    x0 = _corner_index(x + -m, origin[0], vs, n0)
    x1 = _corner_index(x + m, origin[0], vs, n0)
    y0 = _corner_index(y + -m, origin[1], vs, n1)
    y1 = _corner_index(y + m, origin[1], vs, n1)
    z0 = _corner_index(z + -m, origin[2], vs, n2)
    z1 = _corner_index(z + m, origin[2], vs, n2)
    for a in (x0, x1):
        for b in (y0, y1):
            for c in (z0, z1):
                if a >= 0 and b >= 0 and c >= 0:
                    target[a, b, c] = True


@nb.njit(parallel=True, cache=True)
def _mark_triangles(V, T, spacing, m, origin, vs, target):
    """:func:`_mark_cubes` of every interior and edge point of :func:`triangle_sample_chunks`
    (the same points, by the same float64 arithmetic), without making them."""
    for t in nb.prange(T.shape[0]):
        a0, a1, a2 = V[T[t, 0], 0], V[T[t, 0], 1], V[T[t, 0], 2]
        b0, b1, b2 = V[T[t, 1], 0] - a0, V[T[t, 1], 1] - a1, V[T[t, 1], 2] - a2
        c0, c1, c2 = V[T[t, 2], 0] - a0, V[T[t, 2], 1] - a1, V[T[t, 2], 2] - a2
        e0 = b0, b1, b2
        e1 = (V[T[t, 2], 0] - V[T[t, 1], 0], V[T[t, 2], 1] - V[T[t, 1], 1],
              V[T[t, 2], 2] - V[T[t, 1], 2])
        e2 = a0 - V[T[t, 2], 0], a1 - V[T[t, 2], 1], a2 - V[T[t, 2], 2]
        edge = max(np.sqrt(e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]),
                   np.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]),
                   np.sqrt(e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]))
        n = min(max(np.ceil(edge / spacing), 1.0), 64.0)
        k = np.int64(n)
        if k <= 1:
            continue
        for i in range(k + 1):
            wb = i / n
            for j in range(k + 1 - i):
                wc = j / n
                _mark_point(a0 + wb * b0 + wc * c0, a1 + wb * b1 + wc * c1,
                            a2 + wb * b2 + wc * c2, m, origin, vs, target)


_CARVE_RUN = 64  # samples whose voxels are computed at once (a vectorisable loop)
_CARVE_RAYS = 256  # rays per parallel work item

# bits of the carving cell array (one byte per voxel, so a sample reads one cache line)
FREE_HIT = np.uint8(1)  # carved by a ray with a return
FREE_NR = np.uint8(2)  # carved by a no-return ray
BLOCK = np.uint8(4)  # occupied or weak: stops rays with a return
BLOCK_WIDE = np.uint8(8)  # next to (26) a blocking voxel: stops no-return rays


@nb.njit(parallel=True, cache=True)
def _carve_rays(o, oi, dv, i0, i1, step, sx, sy, cell, block, mark):
    """March every ray (in parallel over rays) from sample 0: stop at its first sample whose
    voxel has a ``block`` bit or at sample ``i1``; set ``mark`` on the voxels of the samples
    from ``i0`` on.

    Sample k of ray r is at voxel coordinates ``o[oi[r]] + k step dv[r]`` (float32, grid
    units, +0.5 so truncation rounds), truncated per axis as numpy's ``astype`` and clipped to
    the grid as a flat index. The voxels of a run of samples are computed first (vectorised),
    the run is compacted without branches to the samples that enter a new voxel (and sample
    ``i0``, the first to mark: a sample in the voxel of the one before it reads what that
    one read), and only those read ``cell``. A call only ever sets its ``mark`` bit (the
    other bits of ``cell`` stay as they are), so the result is the same in any order and on
    any number of threads.
    """
    last = cell.shape[0] - 1
    n_rays = dv.shape[0]
    for c in nb.prange((n_rays + _CARVE_RAYS - 1) // _CARVE_RAYS):
        buf = np.empty(_CARVE_RUN, np.int64)
        kept = np.empty(_CARVE_RUN, np.int64)
        kk = np.empty(_CARVE_RUN, np.int64)
        for r in range(c * _CARVE_RAYS, min(n_rays, (c + 1) * _CARVE_RAYS)):
            q = oi[r]
            o0, o1, o2 = o[q, 0], o[q, 1], o[q, 2]
            d0, d1, d2 = dv[r, 0], dv[r, 1], dv[r, 2]
            a, n = np.int64(i0[r]), np.int64(i1[r])
            prev = np.int64(-1)
            k0 = 0
            while k0 < n:
                m = min(_CARVE_RUN, n - k0)
                for j in range(m):
                    t = np.float32(k0 + j) * step
                    f = (np.int64(np.int32(o0 + t * d0)) * sx
                         + np.int64(np.int32(o1 + t * d1)) * sy + np.int64(np.int32(o2 + t * d2)))
                    buf[j] = min(max(f, 0), last)
                cnt = 0
                for j in range(m):  # branch-free compaction: always write, advance if new
                    f = buf[j]
                    kept[cnt] = f
                    kk[cnt] = k0 + j
                    cnt += np.int64((f != prev) | (k0 + j == a))
                    prev = f
                for p in range(cnt):
                    f = kept[p]
                    s = cell[f]
                    if s & block:
                        n = 0  # stop this ray
                        break
                    if kk[p] >= a and not s & mark:  # read first: no write to a set line
                        cell[f] = s | mark
                k0 += m


@nb.njit(parallel=True, cache=True)
def _set_block_bits(block, wide, cell):
    """Replace the blocking bits of ``cell`` by ``block`` and ``wide`` (flat), free bits kept."""
    keep = FREE_HIT | FREE_NR
    for i in nb.prange(cell.shape[0]):
        cell[i] = (cell[i] & keep) | (BLOCK if block[i] else 0) | (BLOCK_WIDE if wide[i] else 0)


def ray_set(dirs: np.ndarray, t0: np.ndarray, t1: np.ndarray, step: float, voxel_size: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What :meth:`OccupancyGrid.carve_rays` takes of rays (unit ``dirs``, spans [t0, t1])
    that does not depend on where the grid lies: the kept rays' mask (t1 > t0), their float32
    directions in voxel units and their first and last sample indices."""
    keep = t1 > t0
    dv = np.ascontiguousarray(dirs[keep] / float(voxel_size), np.float32)
    i0 = np.ceil(t0[keep] / step).astype(np.int64)  # first and last sample of each ray
    i1 = np.floor(t1[keep] / step).astype(np.int64) + 1
    if len(i1) and i1.max() < 2**31:  # (always, on any grid a machine holds)
        i0, i1 = i0.astype(np.int32), i1.astype(np.int32)
    return keep, dv, i0, i1


class OccupancyGrid:
    """Axis-aligned grid of cubic voxels; ``origin`` is the centre of voxel (0, 0, 0).

    ``occupied`` and ``weak`` are boolean grids; what carving reads and writes lives in one
    byte per voxel (``cell``: :data:`FREE_HIT`, :data:`FREE_NR`, :data:`BLOCK`,
    :data:`BLOCK_WIDE`), the blocking bits rebuilt from ``occupied | weak`` before a carve
    that follows new marks.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, voxel_size: float, border: int):
        self.voxel_size = float(voxel_size)
        lo = np.floor(np.asarray(lo, float) / voxel_size) - border
        hi = np.ceil(np.asarray(hi, float) / voxel_size) + border
        self.shape = tuple(int(n) for n in (hi - lo + 1))
        self.origin = lo * voxel_size
        self.border = int(border)
        self.occupied = np.zeros(self.shape, bool)
        self.weak = np.zeros(self.shape, bool)
        self.cell = np.zeros(self.shape, np.uint8)
        self._stale = True  # the blocking bits of ``cell`` predate the last marks

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def free(self) -> np.ndarray:
        """Voxels carved by rays with a return (a new boolean array)."""
        return (self.cell & FREE_HIT).view(bool)

    @property
    def free_nr(self) -> np.ndarray:
        """Voxels carved by no-return rays (a new boolean array)."""
        return ((self.cell & FREE_NR) >> 1).view(bool)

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
        target = self.weak if weak else self.occupied
        pts = np.ascontiguousarray(points, float).reshape(-1, 3)
        m = min(float(margin), 0.49 * self.voxel_size) if margin > 0 else 0.0
        # the corners of the margin cube reach every voxel it touches
        _mark_cubes(pts, m, self.origin.astype(float), self.voxel_size, target)
        self._stale = True

    def mark_mesh(self, vertices: np.ndarray, triangles: np.ndarray, spacing: float,
                  margin: float = 0.0) -> None:
        """:meth:`mark_occupied` of :func:`triangle_sample_chunks` (vertices, then points no
        farther than ~``spacing`` apart on every triangle), the triangles' points marked as
        they are made."""
        V = np.ascontiguousarray(vertices, float).reshape(-1, 3)
        self.mark_occupied(V, margin=margin)
        m = min(float(margin), 0.49 * self.voxel_size) if margin > 0 else 0.0
        T = np.ascontiguousarray(triangles, np.int64).reshape(-1, 3)
        if len(T):
            _mark_triangles(V, T, float(spacing), m, self.origin.astype(float),
                            self.voxel_size, self.occupied)

    def prepare(self) -> None:
        """Build the blocking bits now (before carving)."""
        self._blockers()

    def _blockers(self) -> None:
        if self._stale:
            block = self.occupied | self.weak
            _set_block_bits(block.reshape(-1), dilate26(block).reshape(-1),
                            self.cell.reshape(-1))
            self._stale = False

    def carve_rays(self, origins: np.ndarray, oi: np.ndarray, dv: np.ndarray, i0: np.ndarray,
                   i1: np.ndarray, step: float, no_return: bool) -> None:
        """:meth:`carve` of rays from :func:`ray_set`: ray r starts at ``origins[oi[r]]``."""
        if len(dv) == 0:
            return
        self._blockers()
        o = np.ascontiguousarray(
            ((np.asarray(origins, float).reshape(-1, 3) - self.origin) / self.voxel_size
             + 0.5).astype(np.float32))
        n = self.shape
        _carve_rays(o, np.ascontiguousarray(oi), dv, i0, i1, np.float32(step),
                    np.int64(n[1] * n[2]), np.int64(n[2]), self.cell.reshape(-1),
                    BLOCK_WIDE if no_return else BLOCK, FREE_NR if no_return else FREE_HIT)

    def carve(self, origin: np.ndarray, dirs: np.ndarray, t0: np.ndarray, t1: np.ndarray,
              step: float, no_return: bool) -> None:
        """Mark free the voxels of samples origin + t*dir, t0 <= t <= t1, before any blocker.

        ``origin``: one point (3,) or one per ray (R, 3); ``dirs`` are unit vectors (R, 3);
        samples up to ``t1`` must lie inside the grid (it is built around every ray's carve
        end). The first blocking sample of a ray (an occupied voxel; for ``no_return`` rays,
        one next to an occupied voxel) stops it.
        """
        keep, dv, i0, i1 = ray_set(dirs, t0, t1, step, self.voxel_size)
        org = np.asarray(origin, float)
        if org.ndim == 2:
            org, oi = org[keep], np.arange(len(dv), dtype=np.int32)
        else:
            oi = np.zeros(len(dv), np.int32)
        self.carve_rays(org, oi, dv, i0, i1, step, no_return)

    def state(self) -> np.ndarray:
        """uint8 states; occupied wins over free; the outer ``border`` shell stays unknown."""
        st = np.empty(self.shape, np.uint8)
        _state(self.cell, self.occupied, self.weak, self.border, st)
        return st


@nb.njit(parallel=True, cache=True)
def _state(cell, occupied, weak, border, out):
    """One pass of :meth:`OccupancyGrid.state`: OCCUPIED where occupied; FREE inside the
    border shell where not weak and carved by a ray with a return, or by no-return rays with
    all 6 face neighbours carved (by either kind); UNKNOWN elsewhere."""
    n0, n1, n2 = cell.shape
    both = FREE_HIT | FREE_NR
    for i in nb.prange(n0):
        for j in range(n1):
            for k in range(n2):
                if occupied[i, j, k]:
                    out[i, j, k] = OCCUPIED
                    continue
                c = cell[i, j, k]
                free = (c & FREE_HIT) != 0
                if (not free and (c & FREE_NR) != 0 and 0 < i < n0 - 1 and 0 < j < n1 - 1
                        and 0 < k < n2 - 1):
                    free = ((cell[i - 1, j, k] & both) != 0 and (cell[i + 1, j, k] & both) != 0
                            and (cell[i, j - 1, k] & both) != 0
                            and (cell[i, j + 1, k] & both) != 0
                            and (cell[i, j, k - 1] & both) != 0
                            and (cell[i, j, k + 1] & both) != 0)
                inner = (border <= i < n0 - border and border <= j < n1 - border
                         and border <= k < n2 - border)
                out[i, j, k] = FREE if free and inner and not weak[i, j, k] else UNKNOWN


#: triangles whose samples are made at once (bounds the sample arrays to ~100 MB)
TRIANGLE_CHUNK = 200_000


def triangle_sample_chunks(vertices: np.ndarray, triangles: np.ndarray, spacing: float):
    """Points on every triangle no farther than ~``spacing`` apart (barycentric grids), in
    chunks of at most :data:`TRIANGLE_CHUNK` triangles: the vertices first, then each
    triangle's interior and edge points."""
    V = np.asarray(vertices, float)
    T = np.asarray(triangles, np.int64)
    yield V
    for c in range(0, len(T), TRIANGLE_CHUNK):
        t = T[c:c + TRIANGLE_CHUNK]
        a, b, c3 = V[t[:, 0]], V[t[:, 1]], V[t[:, 2]]
        edge = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c3 - b, axis=1),
                                np.linalg.norm(a - c3, axis=1)]), axis=0)
        nsub = np.clip(np.ceil(edge / spacing), 1, 64).astype(int)
        for n in np.unique(nsub[nsub > 1]):  # n = 1: the vertices themselves
            sel = nsub == n
            i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
            m = (i + j) <= n
            wb, wc = (i[m] / n)[None, :, None], (j[m] / n)[None, :, None]
            A, B, C = a[sel][:, None], b[sel][:, None], c3[sel][:, None]
            yield (A + wb * (B - A) + wc * (C - A)).reshape(-1, 3)

