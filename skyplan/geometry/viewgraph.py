"""The view graph: which planned photos structure from motion can match to each other.

Two views are *linked* when (the rule, numbers in ``cfg.viewpoints.graph_*``, see
docs/algorithms.md "View graph"):

1. they see enough common surface: at least ``graph_min_shared`` co-visible surface samples
   (in frame, in range, below the incidence limit, unoccluded: :func:`observations`), and at
   least ``graph_min_overlap`` of the samples the *smaller* of the two sees;
2. their optical axes differ by at most ``graph_max_axis_deg`` (SIFT matches survive a
   limited change of viewpoint);
3. their baseline is usable: at most ``graph_max_baseline_ratio`` x the mean range to the
   shared samples (beyond that the perspective change breaks matching) and at least
   ``graph_min_baseline_ratio`` x it (a pure rotation triangulates nothing).

Edge weight: shared samples x cos(axis angle) — a proxy for the number of verified matches.
The graph's connected components predict how many models SfM returns; the weakest links are
the lightest edges of its maximum spanning tree (the bottlenecks of the connectivity).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree

from skyplan.geometry.angles import direction_from_angles
from skyplan.geometry.jit import nb


@dataclass(frozen=True)
class LinkRule:
    """Thresholds of the link rule (see the module docstring)."""

    min_shared_m2: float = 2.0
    min_overlap: float = 0.2
    max_axis_deg: float = 45.0
    max_baseline_ratio: float = 1.0
    min_baseline_ratio: float = 0.02

    @classmethod
    def from_config(cls, cfg) -> LinkRule:
        vc = cfg.viewpoints
        return cls(vc.graph_min_shared_m2, vc.graph_min_overlap, vc.graph_max_axis_deg,
                   vc.graph_max_baseline_ratio, vc.graph_min_baseline_ratio)


@dataclass
class ViewGraph:
    """Undirected links ``i[e] < j[e]`` between views ``0 .. n_views-1``."""

    n_views: int
    i: np.ndarray
    j: np.ndarray
    shared: np.ndarray       # co-visible samples
    axis_deg: np.ndarray     # angle between the optical axes
    baseline_m: np.ndarray
    weight: np.ndarray

    def edges(self, ids: list[int] | np.ndarray | None = None) -> list[tuple[int, int, float]]:
        """``(id_a, id_b, weight)`` per link, heaviest first; ``ids`` maps view index -> id."""
        o = np.lexsort((self.j, self.i, -self.weight))
        m = np.arange(self.n_views) if ids is None else np.asarray(ids)
        return [(int(m[self.i[e]]), int(m[self.j[e]]), float(self.weight[e])) for e in o]

    def adjacency(self) -> csr_matrix:
        n = self.n_views
        return coo_matrix((np.r_[self.weight, self.weight], (np.r_[self.i, self.j],
                                                             np.r_[self.j, self.i])),
                          shape=(n, n)).tocsr()

    def components(self) -> tuple[np.ndarray, np.ndarray]:
        """Component label per view (0 = the largest) and the component sizes, largest first."""
        if self.n_views == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        _, lab = connected_components(self.adjacency(), directed=False)
        sizes = np.bincount(lab)
        # canonical: by size, ties by the smallest member view
        first = np.full(len(sizes), self.n_views)
        np.minimum.at(first, lab, np.arange(self.n_views))
        order = np.lexsort((first, -sizes))
        rank = np.empty(len(sizes), np.int64)
        rank[order] = np.arange(len(sizes))
        return rank[lab], sizes[order]

    def weakest_links(self, k: int = 5) -> np.ndarray:
        """Edge indices of the ``k`` lightest edges of the maximum spanning forest."""
        if len(self.i) == 0:
            return np.zeros(0, np.int64)
        n = self.n_views
        # maximum spanning tree = minimum spanning tree of (max + 1 - w) > 0
        cost = self.weight.max() + 1.0 - self.weight
        mst = minimum_spanning_tree(coo_matrix((cost, (self.i, self.j)), shape=(n, n))).tocoo()
        a, b = np.minimum(mst.row, mst.col), np.maximum(mst.row, mst.col)
        key = {(int(x), int(y)): e for e, (x, y) in enumerate(zip(self.i, self.j, strict=True))}
        idx = np.array([key[(int(x), int(y))] for x, y in zip(a, b, strict=True)], np.int64)
        return idx[np.lexsort((idx, self.weight[idx]))][:k]

    def summary(self, ids: list[int] | np.ndarray | None = None, k: int = 5) -> dict[str, Any]:
        """Components, their sizes and the weakest links, for reports."""
        lab, sizes = self.components()
        m = np.arange(self.n_views) if ids is None else np.asarray(ids)
        weak = self.weakest_links(k)
        return {
            "views": int(self.n_views), "links": int(len(self.i)),
            "components": int(len(sizes)), "component_sizes": sizes.tolist(),
            "largest_fraction": float(sizes[0] / self.n_views) if self.n_views else 1.0,
            "isolated_views": int((sizes == 1).sum()),
            "small_component_views": [int(m[v]) for v in np.flatnonzero(lab > 0)][:50],
            "mean_degree": float(2 * len(self.i) / max(1, self.n_views)),
            "weakest_links": [{"a": int(m[self.i[e]]), "b": int(m[self.j[e]]),
                               "shared": int(self.shared[e]),
                               "axis_deg": round(float(self.axis_deg[e]), 2),
                               "baseline_m": round(float(self.baseline_m[e]), 3),
                               "weight": round(float(self.weight[e]), 3)} for e in weak],
        }


#: products (view, sample, view) per chunk of rows of the co-visibility product: bounds its
#: memory (a district block's pool of 70 000 candidates has ~10^9 co-visible pairs before
#: the link rule thins them)
COVIS_WORK = 20_000_000


def _incidence(view: np.ndarray, sample: np.ndarray, n_views: int, n_samples: int
               ) -> csr_matrix:
    """The 0/1 view x sample matrix (duplicate observations count once; sorted indices;
    float32: its products count shared samples exactly up to 2^24)."""
    A = coo_matrix((np.ones(len(view), np.float32), (view, sample)),
                   shape=(n_views, n_samples)).tocsr()
    A.data[:] = 1.0
    return A


@nb.njit(cache=True)
def _row_work(rows, Ap, Aj, deg):
    """Products of each row of ``A`` in ``A @ AT`` (its samples' view counts summed)."""
    out = np.zeros(len(rows), np.int64)
    for q in range(len(rows)):
        i = rows[q]
        for jj in range(Ap[i], Ap[i + 1]):
            out[q] += deg[Aj[jj]]
    return out


@nb.njit(cache=True)
def _first_col(Bp, Bj, s, i, sorted_b):
    """Where the columns > i of row ``s`` of ``B`` start (all of it when not sorted)."""
    if sorted_b:
        return np.searchsorted(Bj[Bp[s]:Bp[s + 1]], i, "right") + Bp[s]
    return Bp[s]


@nb.njit(parallel=True, cache=True)
def _upper_products(rows, Ap, Aj, Bp, Bj, n, sorted_b, n_blocks):
    """The entries (i, k > i, count) of rows ``rows`` of the 0/1 product ``A @ AT`` (CSR
    ``Ap, Aj`` and ``Bp, Bj``), in the order scipy's ``csr_matmat`` emits them: per row, the
    columns in reverse order of first encounter (a linked list through ``nxt``). Columns
    ``k <= i`` are skipped (binary search when ``Bj`` is sorted per row): dropping them
    keeps the others' relative order. Two passes (count, then fill at each row's offset),
    each parallel over ``n_blocks`` blocks of rows with their own scratch arrays."""
    n_rows = len(rows)
    cnt = np.zeros(n_rows, np.int64)
    edges = np.linspace(0, n_rows, n_blocks + 1).astype(np.int64)
    for blk in nb.prange(n_blocks):
        mark = np.full(n, -1, np.int64)
        for q in range(edges[blk], edges[blk + 1]):
            i = rows[q]
            c = 0
            for jj in range(Ap[i], Ap[i + 1]):
                s = Aj[jj]
                for kk in range(_first_col(Bp, Bj, s, i, sorted_b), Bp[s + 1]):
                    k = Bj[kk]
                    if k > i and mark[k] != q:
                        mark[k] = q
                        c += 1
            cnt[q] = c
    off = np.zeros(n_rows + 1, np.int64)
    for q in range(n_rows):
        off[q + 1] = off[q] + cnt[q]
    oi = np.empty(off[n_rows], np.int64)
    oj = np.empty(off[n_rows], np.int64)
    osh = np.empty(off[n_rows], np.int64)
    for blk in nb.prange(n_blocks):
        nxt = np.full(n, -1, np.int64)
        sums = np.zeros(n, np.int64)
        for q in range(edges[blk], edges[blk + 1]):
            i = rows[q]
            head = -2
            length = 0
            for jj in range(Ap[i], Ap[i + 1]):
                s = Aj[jj]
                for kk in range(_first_col(Bp, Bj, s, i, sorted_b), Bp[s + 1]):
                    k = Bj[kk]
                    if k <= i:
                        continue
                    sums[k] += 1
                    if nxt[k] == -1:
                        nxt[k] = head
                        head = k
                        length += 1
            m = off[q]
            for _ in range(length):
                oi[m], oj[m], osh[m] = i, head, sums[head]
                m += 1
                t = head
                head = nxt[t]
                nxt[t] = -1
                sums[t] = 0
    return oi, oj, osh


def _pairs(A: csr_matrix, AT: csr_matrix, rows: np.ndarray | None, per_view: np.ndarray,
           keep=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs ``i < j`` (``i`` in ``rows``, increasing; None: all rows) sharing samples, in
    the sparse product's order, thinned by ``keep`` chunk by chunk (``keep`` returns a mask,
    or a mask and a tuple of per-kept-pair arrays, which are returned after the three).

    A row's pairs depend only on that row of ``A`` and on ``AT`` (the product forms each row
    on its own), so the rows of a subset come out exactly as in the whole product."""
    n_views = A.shape[0]
    rid = np.arange(n_views) if rows is None else np.asarray(rows, np.int64)
    n_rows = len(rid)
    Ap, Aj, Bp, Bj = A.indptr, A.indices, AT.indptr, AT.indices
    sorted_b = bool(AT.has_sorted_indices)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    if n_rows:
        work = np.cumsum(_row_work(rid, Ap, Aj, np.diff(Bp))).astype(np.float64)
        cuts = np.searchsorted(work, np.arange(1, int(work[-1] // COVIS_WORK) + 1)
                               * COVIS_WORK)
        bounds = np.unique(np.concatenate([[0], cuts + 1, [n_rows]]).clip(0, n_rows))
    else:
        bounds = np.zeros(2, np.int64)         # one empty chunk (keep still shapes the output)
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        i, j, sh = _upper_products(rid[a:b], Ap, Aj, Bp, Bj, n_views, sorted_b,
                                   max(1, min(b - a, 2 * nb.get_num_threads())))
        extra: tuple = ()
        if keep is not None:
            m = keep(i, j, sh, per_view)
            if isinstance(m, tuple):             # (mask, arrays of the kept pairs)
                m, extra = m
            i, j, sh = i[m], j[m], sh[m]
        out.append((i, j, sh, *extra))
    return tuple(np.concatenate([o[k] for o in out]) for k in range(len(out[0])))  # type: ignore


def covisibility(view: np.ndarray, sample: np.ndarray, n_views: int, n_samples: int,
                 keep=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pairs ``i < j`` of views that share samples, their shared counts, and per-view counts.

    ``keep(i, j, shared, per_view)`` → mask thins each chunk of rows as it is formed (the
    pairs come out in the same order as from the whole product)."""
    A = _incidence(view, sample, n_views, n_samples)
    per_view = np.asarray(A.sum(axis=1)).ravel().astype(np.int64)
    i, j, sh = _pairs(A, A.T.tocsr(), None, per_view, keep)
    return i, j, sh, per_view


class GraphBuilder:
    """The view graph of a growing set of views (:func:`build`'s rule).

    :meth:`extend` appends views and returns exactly the graph :func:`build` gives for all
    views — the same links in the same order — forming the co-visibility rows only of the
    new views and of the earlier views that share a sample with one: an earlier view's
    sample count and mean range do not change when views are added, and its row of the
    product changes only if a new view shares a sample with it (the rows' pairs keep
    increasing view order; a row is formed whole, so its internal order is the product's)."""

    def __init__(self, cam_pos: np.ndarray, axes: np.ndarray, view: np.ndarray,
                 sample: np.ndarray, range_m: np.ndarray, n_samples: int, rule: LinkRule,
                 sample_area_m2: float):
        self.cam = np.asarray(cam_pos, float).reshape(-1, 3)
        self.axes = np.asarray(axes, float).reshape(-1, 3)
        self.n_samples, self.rule, self.area = n_samples, rule, sample_area_m2
        n = len(self.cam)
        # per view: observations and their summed range (the mean range of the baseline test)
        self.count = np.bincount(view, minlength=n)
        self.range_sum = np.bincount(view, weights=np.asarray(range_m, float), minlength=n)
        self.A = _incidence(view, sample, n, n_samples)
        self.AT = self.A.T.tocsr()
        self.per_view = np.asarray(self.A.sum(axis=1)).ravel().astype(np.int64)
        self.graph = self._links(None)

    def mean_range(self) -> np.ndarray:
        """Mean range of each view's observations (0 without any)."""
        return self.range_sum / np.maximum(self.count, 1)

    @property
    def n_views(self) -> int:
        return len(self.cam)

    def _links(self, rows: np.ndarray | None) -> ViewGraph:
        """The links of the rows ``rows`` (None: all) under the rule."""
        rule, area, n = self.rule, self.area, self.n_views

        mean_range = self.mean_range()

        def linkable(i, j, shared, per):
            """The whole rule per chunk of pairs (no pool-wide (pairs, 3) temporaries)."""
            m = ((shared * area >= rule.min_shared_m2 - 1e-12)
                 & (shared >= rule.min_overlap * np.minimum(per[i], per[j])))
            i, j = i[m], j[m]
            cosang = np.clip(np.einsum("nc,nc->n", self.axes[i], self.axes[j]), -1.0, 1.0)
            axis_deg = np.degrees(np.arccos(cosang))
            base = np.linalg.norm(self.cam[i] - self.cam[j], axis=1)
            depth = 0.5 * (mean_range[i] + mean_range[j])
            ok = ((axis_deg <= rule.max_axis_deg) & (base <= rule.max_baseline_ratio * depth)
                  & (base >= rule.min_baseline_ratio * depth))
            m[m] = ok
            return m, (axis_deg[ok], base[ok])

        i, j, shared, axis_deg, base = _pairs(self.A, self.AT, rows, self.per_view, linkable)
        w = shared * np.cos(np.radians(axis_deg))
        return ViewGraph(n, i, j, shared, axis_deg, base, w)

    def extend(self, cam_pos: np.ndarray, axes: np.ndarray, view: np.ndarray,
               sample: np.ndarray, range_m: np.ndarray) -> ViewGraph:
        """Append views (``view`` numbers them 0.. among the new ones); the new graph."""
        from scipy.sparse import vstack

        n0, k = self.n_views, len(np.asarray(cam_pos).reshape(-1, 3))
        self.cam = np.concatenate([self.cam, np.asarray(cam_pos, float).reshape(-1, 3)])
        self.axes = np.concatenate([self.axes, np.asarray(axes, float).reshape(-1, 3)])
        self.count = np.concatenate([self.count, np.bincount(view, minlength=k)])
        self.range_sum = np.concatenate([self.range_sum, np.bincount(
            view, weights=np.asarray(range_m, float), minlength=k)])
        add = _incidence(view, sample, k, self.n_samples)
        self.A = vstack([self.A, add], format="csr")
        self.AT = self.A.T.tocsr()
        self.per_view = np.concatenate(
            [self.per_view, np.asarray(add.sum(axis=1)).ravel().astype(np.int64)])
        seen = np.unique(sample)
        rows = np.unique(np.r_[self.AT[seen].indices.astype(np.int64), np.arange(n0, n0 + k)])
        fresh, g = self._links(rows), self.graph
        old = ~np.isin(g.i, rows)
        order = np.argsort(np.r_[g.i[old], fresh.i], kind="stable")
        self.graph = ViewGraph(self.n_views, *(np.r_[a[old], b][order] for a, b in zip(
            (g.i, g.j, g.shared, g.axis_deg, g.baseline_m, g.weight),
            (fresh.i, fresh.j, fresh.shared, fresh.axis_deg, fresh.baseline_m, fresh.weight),
            strict=True)))
        return self.graph


def build(cam_pos: np.ndarray, axes: np.ndarray, view: np.ndarray, sample: np.ndarray,
          range_m: np.ndarray, n_samples: int, rule: LinkRule, sample_area_m2: float
          ) -> ViewGraph:
    """View graph from observations (``view[k]`` sees ``sample[k]`` at ``range_m[k]``), each
    sample standing for ``sample_area_m2`` of surface."""
    return GraphBuilder(cam_pos, axes, view, sample, range_m, n_samples, rule,
                        sample_area_m2).graph


def view_graph(viewpoints, points: np.ndarray, normals: np.ndarray, cfg, sample_area_m2: float,
               scene=None, occlusion_tol: float | None = None) -> ViewGraph:
    """The view graph of a :class:`~skyplan.formats.viewpoints.ViewpointSet` over surface
    samples ``points`` / ``normals`` (unit, outward; each ``sample_area_m2`` of surface, e.g.
    from :func:`~skyplan.geometry.sampling.sample_mesh_area`), occluded by ``scene`` (a ray-casting
    scene of the surface mesh, or None). Range limit: the GSD limit; incidence limit:
    ``planning.incidence_max_deg``. ``.edges(viewpoints.ids)`` lists ``(id_a, id_b, weight)``.
    """
    from skyplan.geometry.visibility import observations

    pl = cfg.planning
    vps = viewpoints.viewpoints
    if not vps:
        z = np.zeros(0, np.int64)
        return ViewGraph(0, z, z, z, z.astype(float), z.astype(float), z.astype(float))
    cam = viewpoints.camera
    pos = viewpoints.positions
    yaw = np.array([v.yaw_deg for v in vps])
    pitch = np.array([v.pitch_deg for v in vps])
    r_lim = pl.gsd_max_factor * pl.gsd_m * cam.focal_mm * 1e-3 / cam.pixel_pitch_m
    tol = occlusion_tol if occlusion_tol is not None else 0.5 * pl.voxel_size_m
    obs = observations(pos, yaw, pitch, cam, points, normals, r_lim, pl.incidence_max_deg,
                       scene, tol)
    return build(pos, direction_from_angles(yaw, pitch), obs.view, obs.sample, obs.range_m,
                 len(points), LinkRule.from_config(cfg), sample_area_m2)


def bridge(graph: ViewGraph, selected: np.ndarray, budget: int,
           positions: np.ndarray | None = None, min_spacing: float = 0.0
           ) -> tuple[np.ndarray, int]:
    """Join the selected views into one component with few extra views of the same graph.

    ``graph`` links all candidate views; ``selected`` is the chosen subset. Repeatedly, the
    cheapest chain of unselected candidates from the largest selected component to another
    is added (a node-weighted shortest path: entering an unselected view costs 1, a selected
    one almost nothing; ties go to heavier links), until one component remains, no chain
    exists, or ``budget`` views were added. With ``positions``, no added view lies within
    ``min_spacing`` of a chosen one (a chain that would is retried without its offending
    view). Returns the new selection (sorted) and the number of components left.

    The graph is built once; the shortest-path tree from the largest component is kept and
    updated after each join (:func:`_sssp_update`: the joined views become sources, the
    subtrees of newly blocked views are re-grown from their neighbours), so each join costs
    only the views whose distance changes.
    """
    n = graph.n_views
    chosen = np.zeros(n, bool)
    chosen[np.asarray(selected, np.int64)] = True
    lab_sel, sizes = induced(graph, chosen).components()
    sel_idx = np.flatnonzero(chosen)
    if len(sizes) <= 1 or budget <= 0:
        return sel_idx, int(len(sizes))
    lab = np.full(n, -1, np.int64)
    lab[sel_idx] = lab_sel
    order = np.argsort(lab_sel, kind="stable")
    members = np.split(sel_idx[order], np.cumsum(sizes)[:-1])    # per label (fixed, > 0)
    blocked = np.zeros(n, bool)
    tree = None
    if positions is not None and min_spacing > 0:
        from scipy.spatial import cKDTree

        tree = cKDTree(np.asarray(positions, float))
        blocked = _near(tree, positions, sel_idx, min_spacing, n) & ~chosen
    # the candidate graph, once: entering view v costs 1 if unselected, else ~0; heavier
    # links are slightly cheaper (eps, per directed edge in CSR order)
    rel = graph.weight / max(float(graph.weight.max(initial=0.0)), 1e-12)
    o = np.argsort(np.r_[graph.i, graph.j], kind="stable")
    indptr = np.r_[0, np.cumsum(np.bincount(graph.i, minlength=n)
                                + np.bincount(graph.j, minlength=n))].astype(np.int64)
    nbr = np.r_[graph.j, graph.i].astype(np.int32)[o]
    eps = np.tile(1e-3 * (2.0 - rel), 2)[o]
    del o, rel
    dist, pred = np.full(n, np.inf), np.full(n, -1, np.int64)
    none = np.zeros(0, np.int64)
    _sssp_update(indptr, nbr, eps, chosen, blocked, dist, pred, members[0], none)
    others = sel_idx[lab_sel > 0]
    n_comp, added = len(sizes), 0
    while n_comp > 1 and added < budget:
        others = others[lab[others] > 0]
        d = dist[others]
        k = int(np.argmin(d))                   # the nearest; ties: the smallest index
        if not np.isfinite(d[k]):
            break
        t, path = int(others[k]), []
        while t >= 0 and lab[t] != 0:
            path.append(t)
            t = int(pred[t])
        new = np.array([v for v in path if not chosen[v]], np.int64)
        if added + len(new) > budget:
            break
        if tree is not None and len(new) > 1:
            dd = np.linalg.norm(positions[new][:, None] - positions[new][None], axis=2)
            clash = np.triu(dd < min_spacing, 1)
            if clash.any():                  # block the later of the first clashing pair
                later = int(np.argwhere(clash)[0, 1])
                cut = new[later:later + 1]
                blocked[cut] = True
                _sssp_update(indptr, nbr, eps, chosen, blocked, dist, pred, none, cut)
                continue
        chosen[new] = True
        added += len(new)
        # the path's component and those the new views touch join the largest
        touch = np.concatenate([nbr[indptr[v]:indptr[v + 1]] for v in new] + [np.array(path)])
        merged = np.setdiff1d(lab[touch[chosen[touch]]], [-1, 0])
        lab[new] = 0
        src = np.concatenate([new] + [members[c] for c in merged])
        lab[src] = 0
        n_comp -= len(merged)
        cut = none
        if tree is not None:
            cut = np.flatnonzero(_near(tree, positions, new, min_spacing, n) & ~chosen & ~blocked)
            blocked[cut] = True
        _sssp_update(indptr, nbr, eps, chosen, blocked, dist, pred, src, cut)
    return np.flatnonzero(chosen), int(n_comp)


@nb.njit(cache=True)
def _sssp_update(indptr, nbr, eps, chosen, blocked, dist, pred, sources, cut):
    """Keep ``dist`` / ``pred`` (the shortest-path tree of :func:`bridge`'s node-weighted
    graph from its sources) exact after new ``sources`` (distance 0) and newly blocked views
    ``cut`` (no edge enters one): the tree below each cut view is cleared and re-grown from
    its neighbours, decreases spread from the sources (Dijkstra; heap ties by view index)."""
    inf = np.inf
    queue = np.empty(len(dist), np.int64)
    m = 0
    for c in cut:
        if dist[c] < inf:
            dist[c] = inf
            pred[c] = -1
            queue[m] = c
            m += 1
    r = 0
    while r < m:                             # the subtrees of the cut views
        u = queue[r]
        r += 1
        for e in range(indptr[u], indptr[u + 1]):
            v = nbr[e]
            if pred[v] == u and dist[v] < inf:
                dist[v] = inf
                pred[v] = -1
                queue[m] = v
                m += 1
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for s in sources:
        if dist[s] > 0.0:
            dist[s] = 0.0
            pred[s] = -1
            heapq.heappush(heap, (0.0, np.int64(s)))
    for q in range(m):                       # re-grow the cleared views from their neighbours
        v = queue[q]
        if blocked[v]:
            continue
        step = 0.0 if chosen[v] else 1.0
        for e in range(indptr[v], indptr[v + 1]):
            u = nbr[e]
            nd = dist[u] + step + eps[e]     # (links are symmetric: eps[v->u] = eps[u->v])
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = u
        if dist[v] < inf:
            heapq.heappush(heap, (dist[v], np.int64(v)))
    while len(heap):
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for e in range(indptr[u], indptr[u + 1]):
            v = nbr[e]
            if blocked[v]:
                continue
            nd = d + (0.0 if chosen[v] else 1.0) + eps[e]
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = u
                heapq.heappush(heap, (nd, np.int64(v)))


def _near(tree, positions: np.ndarray, idx: np.ndarray, r: float, n: int) -> np.ndarray:
    """Views within ``r`` of any of the views ``idx`` (a mask over ``n``)."""
    out = np.zeros(n, bool)
    if len(idx):
        hits = tree.query_ball_point(np.asarray(positions, float)[idx], r)
        out[np.concatenate([np.asarray(h, np.int64) for h in hits])] = True
    return out


def reach_labels(graph: ViewGraph, chosen: np.ndarray, usable: np.ndarray | None = None
                 ) -> np.ndarray:
    """Per view of ``graph``, the selected component (0 = the largest, as in
    ``induced(graph, chosen).components()``) it is joined to through the graph of the chosen
    and ``usable`` views (default all), -1 where none: a chosen view keeps its own
    component; another takes the smallest label among the chosen views of its connected
    component. A component's label set is where a chain from it has got so far (its
    frontier)."""
    n = graph.n_views
    lab_sel, _ = induced(graph, chosen).components()
    out = np.full(n, -1, np.int64)
    if n == 0 or not chosen.any():
        return out
    keep = chosen | (np.ones(n, bool) if usable is None else usable)
    sub = induced(graph, keep)
    _, full_k = connected_components(sub.adjacency(), directed=False)
    full = np.full(n, -1, np.int64)
    full[keep] = full_k
    big = np.iinfo(np.int64).max
    best = np.full(int(full_k.max()) + 1, big)
    sel = np.flatnonzero(chosen)
    np.minimum.at(best, full[sel], lab_sel)
    idx = np.flatnonzero(keep)
    hit = best[full[idx]] != big
    out[idx[hit]] = best[full[idx[hit]]]
    out[sel] = lab_sel
    return out


#: pose-cost entries per chunk of :func:`anchor_pairs` (bounds its memory)
ANCHOR_WORK = 4_000_000


def anchor_pairs(positions: np.ndarray, axes: np.ndarray, depth: np.ndarray,
                 label: np.ndarray, rule: LinkRule, per_group: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per view group other than the largest (``label > 0``; 0 = the largest, -1 = none),
    the ``per_group`` (group view, largest-group view) pairs nearest in pose: position change
    in units of the rule's baseline limit (x the mean depth) plus axis change in units of
    its axis limit (ties: the smaller flat index). Returns the pairs as two index arrays
    (group view, main view)."""
    main = np.flatnonzero(label == 0)
    out_a, out_b = [], []
    if len(main) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    step = max(1, ANCHOR_WORK // len(main))
    for g in range(1, int(label.max(initial=0)) + 1):
        grp = np.flatnonzero(label == g)
        best_c, best_f = [], []
        for s in range(0, len(grp), step):
            gg = grp[s:s + step]
            d = np.linalg.norm(positions[gg][:, None] - positions[main][None], axis=2)
            dep = 0.5 * (depth[gg][:, None] + depth[main][None])
            ang = np.degrees(np.arccos(np.clip(axes[gg] @ axes[main].T, -1.0, 1.0)))
            cost = (d / np.maximum(rule.max_baseline_ratio * dep, 1e-9)
                    + ang / rule.max_axis_deg).ravel()
            flat = s * len(main) + np.arange(cost.size)
            k = np.lexsort((flat, cost))[:per_group]
            best_c.append(cost[k])
            best_f.append(flat[k])
        if not best_c:
            continue
        c, f = np.concatenate(best_c), np.concatenate(best_f)
        f = f[np.lexsort((f, c))][:per_group]
        out_a.append(grp[f // len(main)])
        out_b.append(main[f % len(main)])
    if not out_a:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_a), np.concatenate(out_b)


def orbit_poses(target: np.ndarray, pa: np.ndarray, pb: np.ndarray, step_deg: float,
                n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses that keep looking at ``target`` (per pair) while the camera swings, at the
    range of ``pa``, from ``pa`` towards the direction of ``pb`` as seen from the target:
    ``k * step_deg`` (k = 1..n, never past ``pb``'s direction) on the great circle. A view
    and its orbit share the surface around the target, so an orbit grows a chain around an
    obstacle where the straight segment between two views is blocked. Returns positions,
    unit axes (camera -> target) and the pair index of each pose."""
    ua, ub = pa - target, pb - target
    r = np.linalg.norm(ua, axis=1)
    ua = ua / np.maximum(r, 1e-12)[:, None]
    ub = ub / np.maximum(np.linalg.norm(ub, axis=1), 1e-12)[:, None]
    w = np.arccos(np.clip(np.einsum("nc,nc->n", ua, ub), -1.0, 1.0))
    k = np.minimum(np.ceil(w / np.radians(step_deg)), n).astype(np.int64)
    k[(w < 1e-6) | (w > np.pi - 1e-3) | (r < 1e-9)] = 0   # no swing / no unique circle
    pair = np.repeat(np.arange(len(pa)), k)
    step = np.arange(len(pair)) - np.repeat(np.cumsum(k) - k, k) + 1
    ang = np.minimum(step * np.radians(step_deg), w[pair])[:, None]
    wp = w[pair][:, None]
    u = (np.sin(wp - ang) * ua[pair] + np.sin(ang) * ub[pair]) / np.sin(wp)
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-12)[:, None]
    return target[pair] + r[pair][:, None] * u, -u, pair


def interpolate_poses(pa: np.ndarray, aa: np.ndarray, pb: np.ndarray, ab: np.ndarray,
                      depth: np.ndarray, rule: LinkRule, max_steps: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intermediate poses between pose pairs (a, b): positions on the segment, axes on the
    great circle (slerp), at ``t = k / (n + 1)``, k = 1..n, with n the hops needed so each
    hop changes the position by at most half the baseline limit (x ``depth``) and the axis
    by at most half the axis limit (1 <= n <= ``max_steps``). Returns positions, unit axes
    and the pair index of each pose."""
    dist = np.linalg.norm(pb - pa, axis=1)
    cosw = np.clip(np.einsum("nc,nc->n", aa, ab), -1.0, 1.0)
    w = np.arccos(cosw)
    hops = np.maximum(dist / np.maximum(0.5 * rule.max_baseline_ratio * depth, 1e-9),
                      np.degrees(w) / (0.5 * rule.max_axis_deg))
    n = np.clip(np.ceil(hops).astype(np.int64) - 1, 1, max_steps)
    n[cosw < -0.99] = 0                    # (near-opposite axes: no unique great circle)
    pair = np.repeat(np.arange(len(pa)), n)
    k = np.arange(len(pair)) - np.repeat(np.cumsum(n) - n, n) + 1
    t = (k / (n[pair] + 1.0))[:, None]
    pos = pa[pair] + t * (pb[pair] - pa[pair])
    wp = w[pair][:, None]
    s = np.sin(wp)
    small = s[:, 0] < 1e-6
    den = np.where(small, 1.0, s[:, 0])[:, None]
    ca = np.where(small[:, None], 1.0 - t, np.sin((1.0 - t) * wp) / den)
    cb = np.where(small[:, None], t, np.sin(t * wp) / den)
    ax = ca * aa[pair] + cb * ab[pair]
    ax /= np.maximum(np.linalg.norm(ax, axis=1), 1e-12)[:, None]
    return pos, ax, pair


def drop_covered(graph: ViewGraph, selected: np.ndarray, obs, n_fixed: int, k: int
                 ) -> np.ndarray:
    """The selection without its components apart from the largest whose every sample keeps
    at least ``k`` views without them (``obs``: the selection's (view, sample)
    observations; views past the observed ones, e.g. generated bridges, see nothing there).
    Components are tried smallest first (ties: by label); one holding a view below
    ``n_fixed`` is kept. Such a component adds no coverage the rest lacks, and its photos
    would only form a model of their own. Returns the new selection (sorted)."""
    sel = np.sort(np.asarray(selected, np.int64))
    chosen = np.zeros(graph.n_views, bool)
    chosen[sel] = True
    lab, sizes = induced(graph, chosen).components()
    if len(sizes) <= 1:
        return sel
    view, sample = np.asarray(obs.view, np.int64), np.asarray(obs.sample, np.int64)
    comp = np.full(graph.n_views, -1, np.int64)
    comp[sel] = lab
    inside = view < graph.n_views
    view, sample = view[inside], sample[inside]
    n_s = int(sample.max(initial=-1)) + 1
    got = np.bincount(sample[chosen[view]], minlength=n_s)
    for c in np.lexsort((np.arange(len(sizes)), sizes)):
        if c == 0 or (sel[lab == c] < n_fixed).any():
            continue
        m = chosen[view] & (comp[view] == c)
        mine = np.bincount(sample[m], minlength=n_s)
        seen = mine > 0
        if np.all(got[seen] - mine[seen] >= k):
            got -= mine
            chosen[comp == c] = False
    return np.flatnonzero(chosen)


def induced(graph: ViewGraph, keep: np.ndarray) -> ViewGraph:
    """The subgraph on the views where ``keep`` (re-indexed 0..)."""
    idx = np.flatnonzero(keep)
    remap = np.full(graph.n_views, -1, np.int64)
    remap[idx] = np.arange(len(idx))
    e = keep[graph.i] & keep[graph.j]
    return ViewGraph(len(idx), remap[graph.i[e]], remap[graph.j[e]], graph.shared[e],
                     graph.axis_deg[e], graph.baseline_m[e], graph.weight[e])
