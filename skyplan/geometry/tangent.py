"""The paper's tangent-circle shooting direction (§3.2, eq. 1–9), vectorised.

For a sampled surface point P and a planar section B of the dense surface cloud through P
(horizontal for the yaw, vertical for the pitch), with A the centroid of B:

1. T = neighbor(P, B, r): the section points within r of P (eq. 1);
2. N_i = normal(T_i, T): normal of each T_i from a least-squares line through its K nearest
   section neighbours (eq. 2–3);
3. O = mean of the pairwise intersections of those normal lines (eq. 4–5), radius OP;
4. inscribed if AO < AP, circumscribed if AO > AP (step II);
5. shooting direction P→O when inscribed (eq. 6–7), O→P when circumscribed (eq. 8–9).

Degenerate cases are explicit (see :data:`CASES`): a straight section (all normal pairs
parallel, a circle radius above ``straight_radius_factor * r``, or a section that bows across
its chord by less than :data:`SAGITTA_FRACTION` of the circle's sagitta — O is then noise)
uses the line normal at P, pointing away from A; a section with fewer than
``min_section_points`` points, or one that is an area rather than a curve at P (a flat roof
cut horizontally), gives no direction.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
from scipy.spatial import cKDTree

from skyplan.geometry.jit import nb

INSCRIBED, CIRCUMSCRIBED, STRAIGHT, AMBIGUOUS, FEW, AREA = 0, 1, 2, 3, 4, 5
CASES = {INSCRIBED: "inscribed", CIRCUMSCRIBED: "circumscribed", STRAIGHT: "straight",
         AMBIGUOUS: "straight, centroid on the line", FEW: "too few neighbours",
         AREA: "section is an area, not a curve"}
AREA_EIG_RATIO = 0.25     # λmin/λmax of T above this: T is not a curve near P
SAGITTA_FRACTION = 0.5  # a circle's section must bow by this fraction of its sagitta
CENTROID_POINTS = 40000  # dense points used for vertical-section centroids
NEAR_GRID_CELLS = 1 << 26  # near_points marks cells in a dense grid up to this size


@nb.njit(cache=True)
def _line_normal(t, v, i, k, nb_idx, d2):
    """Eq. 2–3 for T_i: unit normal of the least-squares line through its k nearest."""
    n = t.shape[0]
    for j in range(n):
        if v[j]:
            d2[j] = (t[i, 0] - t[j, 0]) ** 2 + (t[i, 1] - t[j, 1]) ** 2
        else:
            d2[j] = np.inf
    kk = min(k, n)
    # the kk nearest (insertion into a sorted list of kk; stable on ties like a sort)
    cnt = 0
    for j in range(n):
        dj = d2[j]
        if dj == np.inf or (cnt == kk and dj >= d2[nb_idx[cnt - 1]]):
            continue
        q = cnt if cnt < kk else kk - 1
        while q > 0 and d2[nb_idx[q - 1]] > dj:
            nb_idx[q] = nb_idx[q - 1]
            q -= 1
        nb_idx[q] = j
        if cnt < kk:
            cnt += 1
    mx = 0.0
    my = 0.0
    for q in range(cnt):
        mx += t[nb_idx[q], 0]
        my += t[nb_idx[q], 1]
    c = max(cnt, 1)
    mx /= c
    my /= c
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for q in range(cnt):
        j = nb_idx[q]
        dx, dy = t[j, 0] - mx, t[j, 1] - my
        sxx += dx * dx
        syy += dy * dy
        sxy += dx * dy
    phi = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    tr = sxx + syy
    disc = math.sqrt(max((sxx - syy) ** 2 + 4 * sxy * sxy, 0.0))
    ratio = (tr - disc) / max(tr + disc, 1e-300) if tr > 0 else 1.0
    return -math.sin(phi), math.cos(phi), ratio


@nb.njit(parallel=True, cache=True)
def _tangent_2d_kernel(P, T, valid, A, r, k_fit, min_points, sin_par, straight_factor):
    M, K = valid.shape
    out = np.zeros((M, 2))
    case = np.full(M, FEW, np.int8)
    centre = np.full((M, 2), np.nan)
    for m in nb.prange(M):
        t = T[m]
        v = valid[m]
        nrm = np.zeros((K, 2))
        nb_idx = np.empty(K, np.int64)
        d2 = np.empty(K)
        ratio0 = 1.0
        cnt = 0
        for i in range(K):
            if v[i]:
                cnt += 1
            a0, a1, rt = _line_normal(t, v, i, k_fit, nb_idx, d2)
            nrm[i, 0], nrm[i, 1] = a0, a1
            if i == 0:
                ratio0 = rt
        # eq. 4-5: mean of the pairwise intersections of the normal lines
        ox = 0.0
        oy = 0.0
        npair = 0
        for i in range(K):
            if not v[i]:
                continue
            for j in range(i + 1, K):
                if not v[j]:
                    continue
                cr = nrm[i, 0] * nrm[j, 1] - nrm[i, 1] * nrm[j, 0]
                if abs(cr) < sin_par:
                    continue
                dx, dy = t[j, 0] - t[i, 0], t[j, 1] - t[i, 1]
                lam = (dx * nrm[j, 1] - dy * nrm[j, 0]) / cr
                ox += t[i, 0] + lam * nrm[i, 0]
                oy += t[i, 1] + lam * nrm[i, 1]
                npair += 1
        c_ = max(npair, 1)
        ox /= c_
        oy /= c_
        px, py = P[m, 0], P[m, 1]
        ax_, ay_ = A[m, 0], A[m, 1]
        rad = math.hypot(ox - px, oy - py)
        ao = math.hypot(ax_ - ox, ay_ - oy)
        ap = math.hypot(ax_ - px, ay_ - py)
        rr = max(rad, 1e-12)
        tx, ty = (ox - px) / rr, (oy - py) / rr
        if ao < ap:
            cx_, cy_, cc = tx, ty, INSCRIBED
        else:
            cx_, cy_, cc = -tx, -ty, CIRCUMSCRIBED
        # the section must bow across its chord by SAGITTA_FRACTION of the circle's sagitta
        mx = 0.0
        my = 0.0
        for i in range(K):
            if v[i]:
                mx += t[i, 0]
                my += t[i, 1]
        cn = max(cnt, 1)
        mx /= cn
        my /= cn
        cxx = 0.0
        cyy = 0.0
        cxy = 0.0
        for i in range(K):
            if v[i]:
                dx, dy = t[i, 0] - mx, t[i, 1] - my
                cxx += dx * dx
                cyy += dy * dy
                cxy += dx * dy
        ph = 0.5 * math.atan2(2 * cxy, cxx - cyy)
        cp, sp = math.cos(ph), math.sin(ph)
        amax, amin, bmax, bmin = -np.inf, np.inf, -np.inf, np.inf
        for i in range(K):
            if v[i]:
                dx, dy = t[i, 0] - mx, t[i, 1] - my
                al = dx * cp + dy * sp
                ac = -dx * sp + dy * cp
                amax, amin = max(amax, al), min(amin, al)
                bmax, bmin = max(bmax, ac), min(bmin, ac)
        half_len = 0.5 * (amax - amin)
        bow = bmax - bmin
        hl = min(half_len, rad)
        sag = rad - math.sqrt(max(rad * rad - hl * hl, 0.0))
        straight = (npair == 0) or (rad > straight_factor * r) or (bow < SAGITTA_FRACTION * sag)
        n0x, n0y = nrm[0, 0], nrm[0, 1]
        side = (px - ax_) * n0x + (py - ay_) * n0y
        amb = abs(side) < 1e-9 + 1e-6 * ap
        if straight:
            sg = 1.0 if side >= 0 else -1.0
            rx, ry = -sg * n0x, -sg * n0y
            cc = AMBIGUOUS if amb else STRAIGHT
        else:
            rx, ry = cx_, cy_
            centre[m, 0], centre[m, 1] = ox, oy
        if cnt < min_points:
            cc = FEW
            rx, ry = 0.0, 0.0
        elif ratio0 > AREA_EIG_RATIO:
            cc = AREA
            rx, ry = 0.0, 0.0
        out[m, 0], out[m, 1] = rx, ry
        case[m] = cc
    return out, case, centre


def tangent_directions_2d(P: np.ndarray, T: np.ndarray, valid: np.ndarray, A: np.ndarray,
                          r: float, k_fit: int, min_points: int, parallel_deg: float,
                          straight_factor: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shooting directions in one section plane.

    ``P`` (M, 2) sample, ``T`` (M, K, 2) section neighbours with ``valid`` (M, K) mask, where
    ``T[:, 0]`` is P itself; ``A`` (M, 2) the section centroid. Returns unit directions (M, 2)
    (zero where undefined), the case per sample (:data:`CASES`) and the circle centres (M, 2).
    """
    return _tangent_2d_kernel(np.ascontiguousarray(P, float), np.ascontiguousarray(T, float),
                              np.ascontiguousarray(valid, np.bool_),
                              np.ascontiguousarray(A, float), float(r), int(k_fit),
                              int(min_points), float(np.sin(np.radians(parallel_deg))),
                              float(straight_factor))


class SlabCache:
    """Sorted slab coordinates and prefix sums of one cloud, by slab name: a plan computes
    directions twice on the same cloud (the samples, then the densified targets) and both
    read the same slabs. Active only inside :func:`shared_slabs`, for the cloud object it
    names (read-only there)."""

    def __init__(self) -> None:
        self.cloud: np.ndarray | None = None
        self.items: dict = {}

    def get(self, cloud: np.ndarray, name, make):
        if cloud is not self.cloud:
            return make()
        if name not in self.items:
            self.items[name] = make()
        return self.items[name]


_SLABS = SlabCache()


@contextlib.contextmanager
def shared_slabs(cloud: np.ndarray):
    """Within the block, :func:`tangent_directions` calls on ``cloud`` (this very array,
    not modified meanwhile) share their slabs; the results are those computed without."""
    prev = _SLABS.cloud, _SLABS.items
    _SLABS.cloud, _SLABS.items = cloud, {}
    try:
        yield
    finally:
        _SLABS.cloud, _SLABS.items = prev


def stable_argsort(a: np.ndarray) -> np.ndarray:
    """``np.argsort(a, kind="stable")`` of a 1-D array without NaNs, faster: a quicksort,
    then equal values put back in index order (the stable order is the (value, index)
    order)."""
    order = np.argsort(a)
    v = a[order]
    same = v[1:] == v[:-1]
    if same.any():
        run = np.zeros(len(a), bool)                 # positions in a run of equal values
        run[1:] = same
        run[:-1] |= same
        pos = np.flatnonzero(run)
        group = np.cumsum(np.concatenate([[True], ~same]))[pos]
        key = np.sort(group.astype(np.int64) * len(a) + order[pos])
        order[pos] = key % len(a)
    return order


def slab_prefix(coord: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``coord`` sorted (stable) and the prefix sums of ``values`` in that order."""
    order = stable_argsort(coord)
    cum = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values[order], axis=0)])
    return coord[order], cum


def slab_centroids(coord: np.ndarray, values: np.ndarray, query: np.ndarray, half: float,
                   prefix: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Mean of ``values`` (N, D) over points with |coord - q| <= half, for each query q
    (``prefix``: :func:`slab_prefix` of ``coord`` and ``values``, when known)."""
    cs, cum = prefix if prefix is not None else slab_prefix(coord, values)
    lo = np.searchsorted(cs, query - half, side="left")
    hi = np.searchsorted(cs, query + half, side="right")
    cnt = np.maximum(hi - lo, 1)
    return (cum[hi] - cum[lo]) / cnt[:, None]


#: fewer ball queries than this run in the calling thread: starting the worker threads costs
#: more (~2 ms a call) than a replan's few samples per section bin take (same results)
THREADED_QUERIES = 512


def _workers(n_queries: int) -> int:
    return -1 if n_queries >= THREADED_QUERIES else 1


def local_centroids(frame_pts: np.ndarray, frame_q: np.ndarray, half: float, radius: float,
                    chunk: int = 2048) -> np.ndarray:
    """In-plane centroid of the slab points within ``radius`` of each query (frame coords
    (u, w, q), q the slab axis): A "from the local structure" instead of the whole slab."""
    tree = cKDTree(frame_pts)
    out = np.empty((len(frame_q), 2))
    for s in range(0, len(frame_q), chunk):
        fq = frame_q[s:s + chunk]
        lists = tree.query_ball_point(fq, float(np.hypot(radius, half)),
                                      workers=_workers(len(fq)))
        lens = np.fromiter(map(len, lists), np.int64, len(lists))
        idx = np.concatenate([np.asarray(x, np.int64) for x in lists]) if lens.sum() else \
            np.zeros(0, np.int64)
        own = np.repeat(np.arange(len(fq)), lens)
        d = frame_pts[idx] - fq[own]
        ok = (np.abs(d[:, 2]) <= half) & (np.hypot(d[:, 0], d[:, 1]) <= radius)
        cnt = np.maximum(np.bincount(own[ok], minlength=len(fq)), 1)
        for c in range(2):
            out[s:s + chunk, c] = np.bincount(own[ok], weights=frame_pts[idx[ok], c],
                                              minlength=len(fq)) / cnt
    return out


def _section_neighbours(tree: cKDTree, frame_pts: np.ndarray, frame_q: np.ndarray, r: float,
                        half: float, k: int, pts_n: np.ndarray | None = None,
                        q_n: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """K nearest section points (in-plane coords, (M, K, 2)) within r of each query point.

    ``frame_pts``/``frame_q`` are points in a frame (u, w, q) where (u, w) span the section
    plane and q is the slab axis, scaled in the tree so in-plane neighbours come first.
    """
    _, idx = tree.query(frame_q * tree_scale(r, half), k=k, distance_upper_bound=r * 1.5)
    ok = idx < len(frame_pts)
    idx = np.where(ok, idx, 0)
    nb = frame_pts[idx]                                                    # (M, K, 3)
    d = nb - frame_q[:, None, :]
    ok &= (np.abs(d[..., 2]) <= half) & (np.hypot(d[..., 0], d[..., 1]) <= r)
    if pts_n is not None and q_n is not None:
        # the far face of a slab thinner than r is not part of P's section line
        ok &= np.einsum("mkc,mc->mk", pts_n[idx], q_n) > -0.5
    # P itself first (it is a dense point, distance 0); keep it valid
    T = nb[..., :2]
    return T, ok


def near_points(points: np.ndarray, queries: np.ndarray, reach: float) -> np.ndarray:
    """Indices (sorted) of ``points`` that may lie within ``reach`` of some query: those in
    a query's cell of a ``reach`` grid or in one of its 26 neighbours (all that do, and some
    more)."""
    if len(queries) == 0 or len(points) == 0 or reach <= 0:
        return np.arange(len(points)) if reach <= 0 else np.zeros(0, np.int64)
    lo = np.minimum(points.min(0), queries.min(0))
    cp = np.floor((points - lo) / reach).astype(np.int64)
    cq = np.floor((queries - lo) / reach).astype(np.int64)
    dims = np.maximum(cp.max(0), cq.max(0)) + 3
    off = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    keys = np.ravel_multi_index((cq[:, None, :] + 1 + off[None]).reshape(-1, 3).T,
                                tuple(dims))
    mine = np.ravel_multi_index((cp + 1).T, tuple(dims))
    n_cells = int(np.prod(dims))
    if n_cells > NEAR_GRID_CELLS:                # a sparse set of cells: sorted lookup
        return np.flatnonzero(np.isin(mine, np.unique(keys)))
    mark = np.zeros(n_cells, bool)
    mark[keys] = True
    return np.flatnonzero(mark[mine])


def tree_scale(r: float, half: float) -> np.ndarray:
    return np.array([1.0, 1.0, max(1.0, r / max(half, 1e-9))])


def tangent_directions(dense: np.ndarray, samples: np.ndarray, r: float, half: float,
                       k_section: int, k_fit: int, min_points: int, parallel_deg: float,
                       straight_factor: float, bins: int = 24,
                       dense_normals: np.ndarray | None = None,
                       sample_normals: np.ndarray | None = None,
                       progress=None, centroid_radius: float = 0.0) -> dict[str, np.ndarray]:
    """3-D shooting directions from a horizontal (yaw) and a vertical (pitch) section.

    The vertical section through P contains the vertical axis and the yaw direction
    (quantised to ``bins`` orientations so slabs and centroids can be shared). When the
    horizontal section gives no yaw (flat roofs, eave undersides), vertical sections along x
    and along y are combined as the two slopes of a height field. Returns ``direction``
    (M, 3) unit, zero where undefined, ``yaw_case`` and ``pitch_case`` (:data:`CASES`).
    ``progress(iterable, description, total)`` may wrap the section loop (a progress bar).
    With normals given, section points facing away from P's side (n·n_P < −0.5: the far face
    of a thin slab) are left out of T. ``centroid_radius`` > 0 takes A over the section
    points within that radius of P (the local structure) instead of the whole slab.
    """
    src, full = dense, np.asarray(dense, float)        # src: the cloud :func:`shared_slabs` names
    P = np.asarray(samples, float)
    M = len(P)
    # the sections read only dense points near the samples: the trees hold just those
    reach = max(1.5 * r, float(np.hypot(centroid_radius, half)) if centroid_radius > 0 else 0)
    local = near_points(full, P, reach)
    dense = full[local]
    if dense_normals is not None:
        dense_normals = np.asarray(dense_normals)[local]
    # --- horizontal section: yaw ---------------------------------------------------------
    sc = tree_scale(r, half)
    htree = cKDTree(dense * sc)
    Th, okh = _section_neighbours(htree, dense, P, r, half, k_section, dense_normals,
                                  sample_normals)
    if centroid_radius > 0:
        Ah = local_centroids(dense, P, half, centroid_radius)
    else:                                     # the whole slab: all of the cloud
        Ah = slab_centroids(None, None, P[:, 2], half, _SLABS.get(
            src, "z", lambda: slab_prefix(full[:, 2], full[:, :2])))
    uh, yaw_case, _ = tangent_directions_2d(P[:, :2], Th, okh, Ah, r, k_fit, min_points,
                                            parallel_deg, straight_factor)
    has_yaw = np.linalg.norm(uh, axis=1) > 0.5
    # --- vertical sections ---------------------------------------------------------------
    theta = np.where(has_yaw, np.arctan2(uh[:, 1], uh[:, 0]), 0.0)
    b_yaw = np.mod(np.rint(theta / np.pi * bins).astype(int), bins)        # line orientation
    pitch_case = np.full(M, FEW, dtype=np.int8)
    v_yaw = np.zeros((M, 2))
    v_x, c_x = np.zeros((M, 2)), np.full(M, FEW, dtype=np.int8)
    v_y, c_y = np.zeros((M, 2)), np.full(M, FEW, dtype=np.int8)
    noyaw = np.flatnonzero(~has_yaw)
    gtree = cKDTree(dense)
    # section centroids of vertical slabs from a fixed random subset (an unbiased estimate)
    def subset() -> np.ndarray:
        return full if len(full) <= CENTROID_POINTS else full[
            np.random.default_rng(0).choice(len(full), CENTROID_POINTS, replace=False)]

    cen = subset() if centroid_radius > 0 else _SLABS.get(src, "subset", subset)
    jobs = [(int(b), np.flatnonzero(has_yaw & (b_yaw == b)), "yaw")
            for b in np.unique(b_yaw[has_yaw])]
    if len(noyaw):
        jobs += [(0, noyaw, "x"), (bins // 2, noyaw, "y")]
    wrap = progress or (lambda it, desc, total: it)
    for b, ids, kind in wrap(jobs, "vertical sections", len(jobs)):
        ang = np.pi * b / bins
        e = np.array([np.cos(ang), np.sin(ang), 0.0])
        q = np.array([-np.sin(ang), np.cos(ang), 0.0])
        # only dense points near this bin's samples enter its (scaled) tree
        near = gtree.query_ball_point(P[ids], r * 1.5, workers=_workers(len(ids)))
        sub = np.unique(np.concatenate([np.asarray(x, np.int64) for x in near]))
        ds = dense[sub]
        frame = np.stack([ds @ e, ds[:, 2], ds @ q], axis=1)
        fq = np.stack([P[ids] @ e, P[ids, 2], P[ids] @ q], axis=1)
        vtree = cKDTree(frame * sc)
        Tv, okv = _section_neighbours(vtree, frame, fq, r, half, k_section,
                                      None if dense_normals is None else dense_normals[sub],
                                      None if sample_normals is None else sample_normals[ids])
        if centroid_radius > 0:
            Av = local_centroids(np.stack([cen @ e, cen[:, 2], cen @ q], axis=1), fq, half,
                                 centroid_radius)
        else:
            Av = slab_centroids(None, None, fq[:, 2], half, _SLABS.get(
                src, ("vertical", bins, int(b)),
                lambda e=e, q=q: slab_prefix(cen @ q, np.stack([cen @ e, cen[:, 2]], axis=1))))
        uv, vc, _ = tangent_directions_2d(fq[:, :2], Tv, okv, Av, r, k_fit, min_points,
                                          parallel_deg, straight_factor)
        if kind == "yaw":
            v_yaw[ids], pitch_case[ids] = uv, vc
        elif kind == "x":
            v_x[ids], c_x[ids] = uv, vc
        else:
            v_y[ids], c_y[ids] = uv, vc
    # yaw from the horizontal section, pitch from the vertical one
    has_v = np.linalg.norm(v_yaw, axis=1) > 0.5
    horiz = np.where(has_v, np.abs(v_yaw[:, 0]), 1.0)
    vert = np.where(has_v, v_yaw[:, 1], 0.0)
    direction = np.concatenate([uh * horiz[:, None], vert[:, None]], axis=1)
    direction[~has_yaw] = 0.0
    # no yaw: height-field combination of the x and y vertical sections (slopes u_s / |u_z|)
    if len(noyaw):
        gx = (np.linalg.norm(v_x, axis=1) > 0.5) & (np.abs(v_x[:, 1]) > 1e-6)
        gy = (np.linalg.norm(v_y, axis=1) > 0.5) & (np.abs(v_y[:, 1]) > 1e-6)
        # an ambiguous straight section has no side of its own: it follows the other one
        ax, ay = c_x == AMBIGUOUS, c_y == AMBIGUOUS
        sz = np.where(gx & ~(ax & ~ay & gy), np.sign(v_x[:, 1]), np.sign(v_y[:, 1]))
        v_x = np.where((ax & (np.sign(v_x[:, 1]) != sz))[:, None], -v_x, v_x)
        v_y = np.where((ay & (np.sign(v_y[:, 1]) != sz))[:, None], -v_y, v_y)
        agree = ~(gx & gy) | (np.sign(v_x[:, 1]) == np.sign(v_y[:, 1]))
        ok = (gx | gy) & agree
        d3 = np.stack([np.where(gx, v_x[:, 0] / np.maximum(np.abs(v_x[:, 1]), 1e-6), 0.0),
                       np.where(gy, v_y[:, 0] / np.maximum(np.abs(v_y[:, 1]), 1e-6), 0.0),
                       sz], axis=1)
        sel = noyaw[ok[noyaw]]
        direction[sel] = d3[sel]
        both_amb = (ax | ~gx) & (ay | ~gy)
        pitch_case[noyaw] = np.where(both_amb[noyaw], AMBIGUOUS,
                                     np.where(gx[noyaw] & ~ax[noyaw], c_x[noyaw], c_y[noyaw]))
    nrm = np.linalg.norm(direction, axis=1)
    direction = np.where(nrm[:, None] > 0, direction / np.maximum(nrm, 1e-12)[:, None], 0.0)
    return {"direction": direction, "yaw_case": yaw_case, "pitch_case": pitch_case}
