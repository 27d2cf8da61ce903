"""Collision-free connections in a voxel map: the dense straight-segment test, shortest paths
around obstacles on a lattice roadmap of the free grid (``scipy.sparse.csgraph.dijkstra``), and
shortcut smoothing with the same clearance test.

Safe space: clearance from occupied *and unknown* space (``VoxelMap.clearance``: ESDF minus
half a voxel's diagonal, trilinear) ≥ the safety distance, and altitude within the drone's
limits. A lattice node is admissible when its own clearance passes; a lattice edge when both
ends are admissible and — unless the 1-Lipschitz bound ``min(end clearance) − length/2``
already proves it — the dense segment test passes.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from skyplan.formats.roadmap import EdgeTests
from skyplan.formats.voxels import VoxelMap
from skyplan.geometry.change import dilate

_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                     if (i, j, k) > (0, 0, 0)], int)  # 13 half-neighbourhood offsets


class FreeSpace:
    """Clearance tests and lazily built shortest paths in one voxel map.

    With ``reuse`` (the :class:`EdgeTests` of a roadmap of an earlier map with the same grid
    and limits), an edge whose ends lie farther than the edge's half length (plus the
    trilinear stencil) from every voxel whose ESDF changed keeps its earlier outcome
    instead of being tested again; :attr:`tests` holds this roadmap's outcomes.
    """

    def __init__(self, vm: VoxelMap, safety_m: float, z_min: float, z_max: float,
                 stride: int = 2, max_nodes: int = 1_000_000, step_m: float = 0.0,
                 reuse: EdgeTests | None = None):
        self.vm = vm
        self.safety = float(safety_m)
        self.z_min, self.z_max = float(z_min), float(z_max)
        self.stride = int(stride)
        self.max_nodes = int(max_nodes)
        self.step = float(step_m) or 0.25 * vm.voxel_size
        self._graph = None
        self._labels = None
        self._node_id = None
        self._known = None
        self.n_queries = 0
        self.reuse = reuse
        self.tests: EdgeTests | None = None
        self.edges_reused = 0

    # straight segments ------------------------------------------------------------------
    def point_ok(self, p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(p)
        return (self.vm.clearance(p) >= self.safety) & (p[:, 2] >= self.z_min - 1e-9) & \
            (p[:, 2] <= self.z_max + 1e-9)

    def segments_ok(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Dense test of each segment a[i] -> b[i] (clearance ≥ safety along its whole length;
        the altitude limits hold along it when they hold at both ends)."""
        a = np.atleast_2d(np.asarray(a, float))
        b = np.atleast_2d(np.asarray(b, float))
        if len(a) == 0:
            return np.zeros(0, bool)
        z_ok = (np.minimum(a[:, 2], b[:, 2]) >= self.z_min - 1e-9) & \
            (np.maximum(a[:, 2], b[:, 2]) <= self.z_max + 1e-9)
        out = z_ok.copy()
        if z_ok.any():
            out[z_ok] = self.vm.segment_clearance(a[z_ok], b[z_ok], self.step) >= self.safety
        return out

    # roadmap ------------------------------------------------------------------------------
    def _lattice(self) -> None:
        """The roadmap's nodes: admissible lattice points (cached); with ``reuse``, which of
        them keep their earlier edges (:meth:`_reusable`)."""
        if self._node_id is not None:
            return
        vm = self.vm
        shape = np.asarray(vm.shape)
        s = self.stride
        while np.prod(np.ceil(shape / s)) > self.max_nodes:
            s += 1
        sub = vm.esdf[::s, ::s, ::s] - vm.margin
        lshape = np.asarray(sub.shape)
        h = s * vm.voxel_size
        zc = vm.origin[2] + np.arange(lshape[2]) * h
        zok = (zc >= self.z_min) & (zc <= self.z_max)
        adm = (sub >= self.safety) & zok[None, None, :]
        node_id = np.full(lshape, -1, np.int64)
        node_id[adm] = np.arange(int(adm.sum()))
        lat = np.argwhere(adm)
        self._s = s
        self._lat = lat
        self._pts = vm.origin + lat * h
        self._cl = sub[adm]
        self._lat_shape = lshape
        self._node_id = node_id
        self._h = h
        self._flat = np.ravel_multi_index(lat.T, lshape) if len(lat) else np.zeros(0, np.int64)
        self._known = self._reusable(s, lshape, lat)

    def _edges(self, lo: np.ndarray, hi: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Edges (node ids a, b, length) with both ends in the lattice box [lo, hi), and the
        sorted keys of those among them whose dense segment test passed."""
        node_id, h, known = self._node_id, self._h, self._known
        n_lat = int(np.prod(self._lat_shape))
        box = node_id[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        bshape = np.asarray(box.shape)
        rows, cols, w, passed = [], [], [], []
        for off in _OFFSETS:
            lo_ = np.maximum(0, -off)
            hi_ = bshape - np.maximum(0, off)
            if np.any(hi_ <= lo_):
                continue
            a = box[lo_[0]:hi_[0], lo_[1]:hi_[1], lo_[2]:hi_[2]]
            b = box[lo_[0] + off[0]:hi_[0] + off[0], lo_[1] + off[1]:hi_[1] + off[1],
                    lo_[2] + off[2]:hi_[2] + off[2]]
            m = (a >= 0) & (b >= 0)
            ia, ib = a[m], b[m]
            length = h * float(np.linalg.norm(off))
            proven = np.minimum(self._cl[ia], self._cl[ib]) - 0.5 * length >= self.safety
            if (~proven).any():
                chk = np.flatnonzero(~proven)
                key = self._flat[ia[chk]] * n_lat + self._flat[ib[chk]]
                okc = np.zeros(len(chk), bool)
                old = np.zeros(len(chk), bool) if known is None else known[ia[chk]] & known[
                    ib[chk]]
                if old.any():
                    pas = self.reuse.passed
                    at = np.minimum(np.searchsorted(pas, key[old]), max(len(pas) - 1, 0))
                    okc[old] = (pas[at] == key[old]) if len(pas) else False
                    self.edges_reused += int(old.sum())
                new = ~old
                okc[new] = self.vm.segment_clearance(self._pts[ia[chk[new]]],
                                                     self._pts[ib[chk[new]]],
                                                     self.step) >= self.safety
                passed.append(key[okc])
                keep = proven.copy()
                keep[chk[okc]] = True
                ia, ib = ia[keep], ib[keep]
            rows.append(ia)
            cols.append(ib)
            w.append(np.full(len(ia), length))
        cat = [np.concatenate(x) if x else np.zeros(0, t)
               for x, t in ((rows, np.int64), (cols, np.int64), (w, float))]
        keys = np.sort(np.concatenate(passed)) if passed else np.zeros(0, np.int64)
        return cat[0], cat[1], cat[2], keys

    def _build(self) -> None:
        """The whole roadmap graph (shortest paths need it; components may not)."""
        self._lattice()
        zero = np.zeros(3, int)
        r, c, ww, keys = self._edges(zero, self._lat_shape)
        if self.tests is None:
            self.tests = EdgeTests(self.vm, self._s, keys)
        n = len(self._pts)
        # both directions stored, so Dijkstra runs directed (no per-query transpose)
        self._graph = coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]),
                                                            np.concatenate([c, r]))),
                                 shape=(n, n)).tocsr()

    def _reusable(self, s: int, lshape: np.ndarray, lat: np.ndarray) -> np.ndarray | None:
        """Per lattice node: True where earlier tests of its edges still hold (None: none).

        An ESDF change matters only where the smaller of the two values is below
        ``safety + margin + max(half the longest edge, a voxel diagonal)``: above it, every
        node reading it is admissible and proven on either map, and every trilinear sample
        it enters clears the safety distance on either map (the ESDF is 1-Lipschitz), so no
        test it takes part in can change.
        """
        r, vm = self.reuse, self.vm
        if r is None or r.stride != s or r.grid.shape != vm.shape or \
                r.grid.voxel_size != vm.voxel_size or not np.array_equal(r.grid.origin,
                                                                          vm.origin):
            return None
        if r.grid is vm:                # the tests ran on this very map: all hold
            return np.ones(len(lat), bool)
        high = self.safety + vm.margin + vm.voxel_size * np.sqrt(3) * max(1.0, 0.5 * s) + 1e-3
        ne = np.flatnonzero(r.grid.esdf != vm.esdf)       # few: compare only those
        moved = np.zeros(vm.shape, bool)
        moved.reshape(-1)[ne] = np.minimum(r.grid.esdf.reshape(-1)[ne],
                                           vm.esdf.reshape(-1)[ne]) < high
        for ax in range(3):             # beyond the grid the ESDF reads 0 (not Lipschitz)
            for end in (0, -1):
                sl = tuple(end if i == ax else slice(None) for i in range(3))
                moved[sl] |= r.grid.esdf[sl] != vm.esdf[sl]
        # an edge's points lie within half its length (<= s·√3/2 voxels) of one end, and the
        # trilinear ESDF reads one voxel beyond a point
        reach = int(np.ceil(s * np.sqrt(3) / 2)) + 1
        near = dilate(moved, reach)
        return ~near[::s, ::s, ::s][tuple(lat.T)] if len(lat) else np.zeros(0, bool)

    def _labels_from_reuse(self) -> np.ndarray | None:
        """Components of this roadmap from the earlier one's, rebuilding only a box around
        the nodes whose edges may have changed (None: no earlier components, or the change
        may split a component beyond any box up to half the lattice: build it all).

        Exact: outside the box every edge is the earlier one. When each earlier component
        meets the box's border in a single component of the box's new graph, every earlier
        path that crossed the box can be rerouted through it, so earlier components stay
        connected outside the box; box components join the earlier components they touch
        (merges) or are components of their own (enclosed pockets).
        """
        r, known = self.reuse, self._known
        lshape = self._lat_shape
        n_lat = int(np.prod(lshape))
        if known is None or r.labels is None or len(r.labels) != n_lat:
            return None
        old = np.asarray(r.labels, np.int64)
        node_old = old[self._flat]
        if len(node_old) and node_old[known].min(initial=0) < 0:
            return None                     # an unchanged node that was none before: stale
        if known.all():
            self.tests = EdgeTests(self.vm, self._s, r.passed)
            return node_old
        lat = self._lat
        lo_r, hi_r = lat[~known].min(0), lat[~known].max(0) + 1
        margin = 2
        while True:
            lo, hi = np.maximum(lo_r - margin, 0), np.minimum(hi_r + margin, lshape)
            if np.prod(hi - lo) > 0.5 * n_lat:
                return None
            lo1, hi1 = np.maximum(lo - 1, 0), np.minimum(hi + 1, lshape)
            a, b, _, keys = self._edges(lo1, hi1)
            in_box = np.all((lat >= lo) & (lat < hi), axis=1)
            both = in_box[a] & in_box[b]
            cross = in_box[a] ^ in_box[b]
            ids = np.flatnonzero(in_box)
            local = np.full(len(lat), -1, np.int64)
            local[ids] = np.arange(len(ids))
            g = coo_matrix((np.ones(int(both.sum())), (local[a[both]], local[b[both]])),
                           shape=(len(ids), len(ids)))
            n_box, comp = connected_components(g, directed=False)
            inner = np.where(in_box[a[cross]], a[cross], b[cross])
            outer = np.where(in_box[a[cross]], b[cross], a[cross])
            pairs = np.unique(np.stack([node_old[outer], comp[local[inner]]], 1), axis=0)
            if len(pairs) == 0 or np.all(np.diff(pairs[:, 0]) > 0):
                break                       # each earlier component meets one box component
            margin *= 2
        n_old = int(old.max(initial=-1)) + 1
        join = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], n_old + pairs[:, 1])),
                          shape=(n_old + n_box, n_old + n_box))
        final = connected_components(join, directed=False)[1]
        lab = final[np.maximum(node_old, 0)]
        lab[ids] = final[n_old + comp]
        # the earlier tests outside the (one-node larger) box, the new ones inside it
        pas = r.passed
        in_box1 = np.zeros(tuple(lshape), bool)
        in_box1[lo1[0]:hi1[0], lo1[1]:hi1[1], lo1[2]:hi1[2]] = True
        in_box1 = in_box1.reshape(-1)
        inside = in_box1[pas // n_lat] & in_box1[pas % n_lat]
        merged = np.sort(np.concatenate([pas[~inside], keys]), kind="stable")  # disjoint
        self.tests = EdgeTests(self.vm, self._s, merged)
        return lab

    def _attach_many(self, pts: np.ndarray, chunk: int = 4096
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lattice nodes near each of ``pts`` reachable in a straight safe segment: flat
        (point index, node id, length) triples, in candidate order per point."""
        self._lattice()
        pts = np.atleast_2d(np.asarray(pts, float))
        rad = 2
        rng = np.arange(-rad, rad + 1)
        offs = np.stack(np.meshgrid(rng, rng, rng, indexing="ij"), -1).reshape(-1, 3)
        out_p, out_n = [], []
        for s in range(0, len(pts), chunk):
            p = pts[s:s + chunk]
            base = np.rint((p - self.vm.origin) / self._h).astype(int)
            cand = (base[:, None, :] + offs[None]).reshape(-1, 3)
            pi = np.repeat(np.arange(s, s + len(p)), len(offs))
            inside = np.all((cand >= 0) & (cand < self._lat_shape), axis=1)
            cand, pi = cand[inside], pi[inside]
            ids = self._node_id[cand[:, 0], cand[:, 1], cand[:, 2]]
            pi, ids = pi[ids >= 0], ids[ids >= 0]
            ok = self.segments_ok(pts[pi], self._pts[ids])
            out_p.append(pi[ok])
            out_n.append(ids[ok])
        pi = np.concatenate(out_p) if out_p else np.zeros(0, np.int64)
        ids = np.concatenate(out_n) if out_n else np.zeros(0, np.int64)
        return pi, ids, np.linalg.norm(self._pts[ids] - pts[pi], axis=1)

    def _attach(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lattice nodes near ``p`` reachable from it in a straight safe segment, and lengths."""
        _, ids, length = self._attach_many(np.asarray(p, float)[None])
        return ids, length

    def node_components(self) -> np.ndarray:
        """Connected-component label of every lattice node, numbered in order of each
        component's first node (cached; kept in :attr:`tests` for a later replan)."""
        if self._labels is None:
            self._lattice()
            lab = self._labels_from_reuse()
            if lab is None:
                if self._graph is None:
                    self._build()
                lab = connected_components(self._graph, directed=False)[1]
            self._labels = canonical_labels(lab)
            full = np.full(int(np.prod(self._lat_shape)), -1, np.int32)
            full[self._flat] = self._labels
            self.tests.labels = full
        return self._labels

    def reachable(self, sources: np.ndarray, points: np.ndarray) -> np.ndarray:
        """True where a point is connected through safe space to *every* source (each point
        and source attached to the roadmap by a safe straight segment, or joined to a source
        by one). Sources that reach nothing make every point unreachable.

        A point whose nearest lattice node is attached and in every source's component is
        decided by that one segment test; only the others try all their nearby nodes."""
        src = np.atleast_2d(np.asarray(sources, float))
        pts = np.atleast_2d(np.asarray(points, float))
        if len(pts) == 0:
            return np.zeros(0, bool)
        lab = self.node_components()
        spi, sids, _ = self._attach_many(src)
        comps = [np.unique(lab[sids[spi == k]]) for k in range(len(src))]
        near = np.rint((pts - self.vm.origin) / self._h).astype(int)
        inside = np.all((near >= 0) & (near < self._lat_shape), axis=1)
        node = np.full(len(pts), -1, np.int64)
        node[inside] = self._node_id[tuple(near[inside].T)]
        ok = node >= 0
        for c in comps:
            ok[ok] = np.isin(lab[node[ok]], c)
        ok[ok] = self.segments_ok(pts[ok], self._pts[node[ok]])
        rest = np.flatnonzero(~ok)
        if len(rest):
            ok[rest] = self._reachable_all(src, comps, pts[rest])
        return ok

    def _reachable_all(self, src: np.ndarray, comps: list[np.ndarray], pts: np.ndarray
                       ) -> np.ndarray:
        """:meth:`reachable` trying every nearby lattice node of each point."""
        lab = self.node_components()
        ok = np.ones(len(pts), bool)
        pi, ids, _ = self._attach_many(pts)
        attached = np.zeros(len(pts), bool)
        attached[pi] = True
        for k in range(len(src)):
            hit = np.zeros(len(pts), bool)
            hit[pi[np.isin(lab[ids], comps[k])]] = True
            # a point on no lattice node may still see this source directly
            lone = np.flatnonzero(~attached)
            if len(lone):
                hit[lone] = self.segments_ok(pts[lone], np.repeat(src[k][None], len(lone), 0))
            ok &= hit
        return ok

    def shortest_path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """Safe polyline a -> b (straight when the segment is safe, else around obstacles on
        the roadmap, then smoothed); None when b cannot be reached from a."""
        return self.shortest_paths(a, np.asarray(b, float)[None])[0]

    def shortest_paths(self, a: np.ndarray, targets: np.ndarray) -> list[np.ndarray | None]:
        """:meth:`shortest_path` from ``a`` to each of ``targets`` (one Dijkstra for all)."""
        a = np.asarray(a, float)
        targets = np.atleast_2d(np.asarray(targets, float))
        out: list[np.ndarray | None] = [None] * len(targets)
        straight = self.segments_ok(np.repeat(a[None], len(targets), 0), targets)
        todo = []
        for t, ok in enumerate(straight):
            if ok:
                out[t] = np.stack([a, targets[t]])
            else:
                todo.append(t)
        if not todo:
            return out
        if self._graph is None:
            self._build()
        sa, la = self._attach(a)
        if len(sa) == 0:
            return out
        attach = {t: self._attach(targets[t]) for t in todo}
        todo = [t for t in todo if len(attach[t][0])]
        self.n_queries += len(todo)
        src_off = np.full(len(self._pts), np.inf)
        src_off[sa] = la
        d = float(np.linalg.norm(targets[todo] - a, axis=1).max()) if todo else 0.0
        for lim in (1.3 * d + 10 * self._h, 2.0 * d + 20 * self._h, np.inf):
            if not todo:
                break
            dist, pred, src = dijkstra(self._graph, directed=True, indices=sa,
                                       return_predecessors=True, min_only=True, limit=lim)
            left = []
            for t in todo:
                sb, lb = attach[t]
                tot = dist[sb] + lb + np.where(src[sb] >= 0, src_off[np.maximum(src[sb], 0)],
                                               np.inf)
                k = int(np.argmin(tot))
                if not np.isfinite(tot[k]):
                    left.append(t)
                    continue
                node = int(sb[k])
                chain = [node]
                while pred[node] >= 0:
                    node = int(pred[node])
                    chain.append(node)
                chain.reverse()
                out[t] = self.smooth(np.vstack([a[None], self._pts[chain], targets[t][None]]))
            todo = left
        return out

    def distances(self, a: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Roadmap estimate of the collision-free path length from ``a`` to each target (one
        Dijkstra): the lattice distance to the admissible node nearest the target plus that
        node's straight distance to it; inf where not connected. For ranking and budgets, not
        for flying (the ends are not segment-checked)."""
        from scipy.spatial import cKDTree

        a = np.asarray(a, float)
        targets = np.atleast_2d(np.asarray(targets, float))
        out = np.full(len(targets), np.inf)
        if self._graph is None:
            self._build()
        sa, la = self._attach(a)
        if len(sa) == 0 or len(self._pts) == 0 or len(targets) == 0:
            return out
        if getattr(self, "_tree", None) is None:
            self._tree = cKDTree(self._pts)
        dist, _, src = dijkstra(self._graph, directed=True, indices=sa,
                                return_predecessors=True, min_only=True)
        src_off = np.full(len(self._pts), np.inf)
        src_off[sa] = la
        total = dist + np.where(src >= 0, src_off[np.maximum(src, 0)], np.inf)
        d, j = self._tree.query(targets)
        return total[j] + d

    def smooth(self, poly: np.ndarray) -> np.ndarray:
        """Greedy shortcutting: from each kept vertex jump to the farthest vertex it sees along a
        safe straight segment."""
        poly = np.asarray(poly, float)
        keep = [0]
        i = 0
        n = len(poly)
        while i < n - 1:
            js = np.arange(i + 1, n)
            ok = self.segments_ok(np.repeat(poly[i][None], len(js), 0), poly[js])
            ok[0] = True  # the original edge is safe by construction
            i = int(js[np.nonzero(ok)[0].max()])
            keep.append(i)
        return poly[keep]


def canonical_labels(lab: np.ndarray) -> np.ndarray:
    """Component labels renumbered 0, 1, ... in order of each component's first element (the
    same numbers for the same partition, however it was computed)."""
    if len(lab) == 0:
        return np.zeros(0, np.int64)
    _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inv.ravel()]


def polyline_length(poly: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
