"""Which photos to match: pairs chosen by what the planned cameras see, not by distance.

The planned cameras (pose + intrinsics from ``poses.json``) are tested against area samples of
the fused surface mesh (frustum, incidence, occlusion: :func:`skyplan.geometry.visibility.
observations`) and linked by the planner's view-graph rule (:mod:`skyplan.geometry.viewgraph`:
enough shared surface, axes close enough, a usable baseline; weight = shared samples ×
cos(axis angle)). Every photo is matched with its ``neighbors`` heaviest links. Where those
leave photo groups apart (the eave ring looking up, the facade/roof views looking down), each
photo is also paired with its ``bridge_neighbors`` most-overlapping co-visible photos of
*other* groups at any axis angle below 90°, so that every link the surface allows is tried.
Numbers in docs/algorithms.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from skyplan.formats.images import PoseRecord
from skyplan.geometry import viewgraph
from skyplan.geometry.angles import angles_from_direction
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.geometry.visibility import observations, raycasting_scene


@dataclass
class PairPlan:
    """Image pairs to match (indices into ``names``, i < j) and how they were chosen."""

    names: list[str]
    pairs: np.ndarray                    # (P, 2) int
    stats: dict[str, Any] = field(default_factory=dict)

    def name_pairs(self) -> list[tuple[str, str]]:
        return [(self.names[i], self.names[j]) for i, j in self.pairs]


def observe(poses: list[PoseRecord], vertices: np.ndarray, triangles: np.ndarray,
            n_samples: int, max_range_m: float, max_incidence_deg: float, seed: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
    """(photo, sample, range) of every observation of the mesh samples, the sample count and
    the surface area each sample stands for."""
    pts, _, nrm, area = sample_mesh_area(vertices, triangles, n_samples, seed=seed)
    scene = raycasting_scene(vertices, triangles)
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(poses):
        key = (round(float(p.K[0, 0]), 3), round(float(p.K[1, 1]), 3), p.width, p.height)
        groups.setdefault(key, []).append(i)
    view, sample, rng = [], [], []
    for (fx, fy, w, h), idx in sorted(groups.items()):
        T = np.stack([poses[i].world_T_cam for i in idx])
        heading, pitch = angles_from_direction(T[:, :3, 2])
        cam = SimpleNamespace(fx_px=fx, fy_px=fy, width_px=w, height_px=h)
        obs = observations(T[:, :3, 3], heading, pitch, cam, pts, nrm, max_range_m,
                           max_incidence_deg, scene, occlusion_tol=0.02 + 1e-3 * max_range_m)
        view.append(np.asarray(idx)[obs.view])
        sample.append(obs.sample)
        rng.append(obs.range_m)
    cat = [np.concatenate(x) if x else np.zeros(0) for x in (view, sample, rng)]
    return cat[0].astype(np.int64), cat[1].astype(np.int64), cat[2], len(pts), float(area)


def plan_pairs(poses: list[PoseRecord], vertices: np.ndarray, triangles: np.ndarray,
               rule: viewgraph.LinkRule, neighbors: int, bridge_neighbors: int,
               n_samples: int, max_range_m: float, max_incidence_deg: float,
               seed: int) -> PairPlan:
    """The pairing rule of the module docstring."""
    names = [p.image for p in poses]
    V = len(poses)
    view, sample, rng, S, area = observe(poses, vertices, triangles, n_samples, max_range_m,
                                   max_incidence_deg, seed)
    centres = np.stack([p.world_T_cam[:3, 3] for p in poses])
    axes = np.stack([p.world_T_cam[:3, 2] for p in poses])
    graph = viewgraph.build(centres, axes, view, sample, rng, S, rule, area)
    chosen = _top_k(graph.i, graph.j, graph.weight, V, neighbors)
    g_all = csr_matrix((np.ones(len(chosen)), (chosen[:, 0], chosen[:, 1])), shape=(V, V))
    n_groups, label = connected_components(g_all, directed=False)
    bridges = np.zeros((0, 2), np.int64)
    if n_groups > 1 and bridge_neighbors > 0:
        bridges = Covisibility.of(view, sample, S, axes).cross_top_k(label, bridge_neighbors,
                                                                      90.0)
    pairs = np.unique(np.concatenate([chosen, bridges]), axis=0)
    g = csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(V, V))
    n_final, final_label = connected_components(g, directed=False)
    per_view = np.bincount(view, minlength=V)
    stats = {"rule": "view graph of the planned cameras on the fused surface "
                     "(skyplan.geometry.viewgraph) + bridges across its groups",
             "samples": int(S), "pairs": int(len(pairs)), "view_graph_links": int(len(graph.i)),
             "bridge_pairs": int(len(bridges)),
             "photos_without_surface": int(np.sum(per_view == 0)),
             "candidate_groups": int(n_groups),
             "candidate_group_sizes": sorted(np.bincount(label).tolist(), reverse=True),
             "pair_graph_components": int(n_final),
             "pair_graph_component_sizes": sorted(np.bincount(final_label).tolist(),
                                                  reverse=True),
             "neighbors": neighbors, "bridge_neighbors": bridge_neighbors}
    return PairPlan(names=names, pairs=pairs, stats=stats)


class Covisibility:
    """Co-visible photo pairs of a set of poses over a mesh (observations, shared samples and
    axis cosines formed once), for :meth:`cross_top_k` with any grouping of the photos."""

    def __init__(self, poses: list[PoseRecord], vertices: np.ndarray, triangles: np.ndarray,
                 n_samples: int, max_range_m: float, max_incidence_deg: float, seed: int):
        view, sample, _, S, _ = observe(poses, vertices, triangles, n_samples, max_range_m,
                                        max_incidence_deg, seed)
        self._set(view, sample, S, np.stack([p.world_T_cam[:3, 2] for p in poses]))

    @classmethod
    def of(cls, view: np.ndarray, sample: np.ndarray, S: int, axes: np.ndarray
           ) -> Covisibility:
        """From observations already made (photo and sample index of each) and the axes."""
        obj = cls.__new__(cls)
        obj._set(view, sample, S, axes)
        return obj

    def _set(self, view: np.ndarray, sample: np.ndarray, S: int, axes: np.ndarray) -> None:
        self.n = len(axes)
        self.i, self.j, shared, per = viewgraph.covisibility(view, sample, self.n, S)
        self.cos = np.einsum("nc,nc->n", axes[self.i], axes[self.j])
        self.overlap = shared / np.maximum(np.minimum(per[self.i], per[self.j]), 1)

    def cross_top_k(self, label: np.ndarray, k: int, max_axis_deg: float) -> np.ndarray:
        """Each photo's ``k`` most-overlapping co-visible photos of *another* group
        (``label``), optical axes less than ``max_axis_deg`` apart: (P, 2) pairs, i < j."""
        label = np.asarray(label)
        cross = (label[self.i] != label[self.j]) & (self.cos > np.cos(np.radians(max_axis_deg)))
        return _top_k(self.i[cross], self.j[cross], self.overlap[cross], self.n, k)


    def partners(self, source: np.ndarray, target: np.ndarray, k: int, max_axis_deg: float
                 ) -> np.ndarray:
        """Each ``source`` photo's ``k`` most-overlapping co-visible ``target`` photos (bool
        masks over the photos), optical axes less than ``max_axis_deg`` apart: (P, 2), i < j."""
        ok = self.cos > np.cos(np.radians(max_axis_deg))
        a = np.concatenate([self.i[ok], self.j[ok]])
        b = np.concatenate([self.j[ok], self.i[ok]])
        s = np.concatenate([self.overlap[ok], self.overlap[ok]])
        sel = np.asarray(source, bool)[a] & np.asarray(target, bool)[b]
        a, b, s = a[sel], b[sel], s[sel]
        if len(a) == 0 or k <= 0:
            return np.zeros((0, 2), np.int64)
        order = np.lexsort((b, -s, a))                   # by photo, best first, ties by id
        a, b = a[order], b[order]
        rank = np.arange(len(a)) - np.searchsorted(a, a)
        keep = rank < k
        lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
        return np.unique(np.stack([lo, hi], axis=1), axis=0).astype(np.int64)


def cross_group_pairs(poses: list[PoseRecord], vertices: np.ndarray, triangles: np.ndarray,
                      label: np.ndarray, neighbors: int, max_axis_deg: float, n_samples: int,
                      max_range_m: float, max_incidence_deg: float, seed: int) -> np.ndarray:
    """:meth:`Covisibility.cross_top_k` of the poses over the mesh, for one grouping."""
    return Covisibility(poses, vertices, triangles, n_samples, max_range_m, max_incidence_deg,
                        seed).cross_top_k(label, neighbors, max_axis_deg)


def _top_k(i: np.ndarray, j: np.ndarray, score: np.ndarray, V: int, k: int) -> np.ndarray:
    """Union over photos of each photo's ``k`` best-scoring pairs, as sorted (i < j) rows."""
    if len(i) == 0 or k <= 0:
        return np.zeros((0, 2), np.int64)
    a = np.concatenate([i, j])
    b = np.concatenate([j, i])
    s = np.concatenate([score, score])
    order = np.lexsort((b, -s, a))                       # by photo, best first, ties by id
    a, b = a[order], b[order]
    start = np.searchsorted(a, np.arange(V))
    rank = np.arange(len(a)) - start[a]
    sel = rank < k
    lo, hi = np.minimum(a[sel], b[sel]), np.maximum(a[sel], b[sel])
    return np.unique(np.stack([lo, hi], axis=1), axis=0).astype(np.int64)
