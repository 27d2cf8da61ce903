"""Which photos to match: pairs chosen by what the planned cameras see, not by distance.

The co-visibility rule: each planned camera (pose + intrinsics from ``poses.json``) is tested
against area samples of the fused surface mesh (frustum, incidence, occlusion by one batched
ray cast, :func:`skyplan.geometry.visibility.observations`). Two photos *share* a sample when
both see it; their overlap is ``o_ij = |S_i ∩ S_j| / min(|S_i|, |S_j|)`` and their axis angle
``θ_ij`` is the angle between the optical axes. A pair is a *candidate* when
``o_ij ≥ min_overlap`` and ``θ_ij ≤ max_axis_angle_deg`` (SIFT stops matching across large
viewpoint changes); its score is ``o_ij · (1 − θ_ij / 90°)``. Every photo is matched with its
``neighbors`` best candidates. Where the candidates leave the photos in several groups (the
eave ring looking up and the facade/roof views looking down), each photo is also paired with
its ``bridge_neighbors`` best co-visible photos of *other* groups at any axis angle below 90°,
so that every link the surface allows is tried. Numbers in docs/algorithms.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components

from skyplan.formats.images import PoseRecord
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


def covisibility(poses: list[PoseRecord], vertices: np.ndarray, triangles: np.ndarray,
                 n_samples: int, max_range_m: float, max_incidence_deg: float,
                 seed: int) -> tuple[csr_matrix, np.ndarray]:
    """Shared-sample counts between photos (V, V) and samples seen per photo (V,)."""
    pts, _, nrm, _ = sample_mesh_area(vertices, triangles, n_samples, seed=seed)
    scene = raycasting_scene(vertices, triangles)
    V = len(poses)
    rows, cols = [], []
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(poses):
        key = (round(float(p.K[0, 0]), 3), round(float(p.K[1, 1]), 3), p.width, p.height)
        groups.setdefault(key, []).append(i)
    for (fx, fy, w, h), idx in sorted(groups.items()):
        idx_a = np.asarray(idx)
        T = np.stack([poses[i].world_T_cam for i in idx])
        heading, pitch = angles_from_direction(T[:, :3, 2])
        cam = SimpleNamespace(fx_px=fx, fy_px=fy, width_px=w, height_px=h)
        obs = observations(T[:, :3, 3], heading, pitch, cam, pts, nrm, max_range_m,
                           max_incidence_deg, scene,
                           occlusion_tol=0.02 + 1e-3 * max_range_m)
        rows.append(idx_a[obs.view])
        cols.append(obs.sample)
    r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    A = coo_matrix((np.ones(len(r), np.float32), (r, c)), shape=(V, len(pts))).tocsr()
    A.data[:] = 1.0                                       # duplicates -> one observation
    return (A @ A.T).tocsr(), np.asarray(A.sum(axis=1)).ravel()


def plan_pairs(poses: list[PoseRecord], vertices: np.ndarray, triangles: np.ndarray,
               neighbors: int, bridge_neighbors: int, min_overlap: float,
               max_axis_angle_deg: float, n_samples: int, max_range_m: float,
               max_incidence_deg: float, seed: int) -> PairPlan:
    """The pairing rule of the module docstring."""
    names = [p.image for p in poses]
    V = len(poses)
    C, n_seen = covisibility(poses, vertices, triangles, n_samples, max_range_m,
                             max_incidence_deg, seed)
    C = C.tocoo()
    i, j, shared = C.row, C.col, C.data.astype(float)
    keep = i < j
    i, j, shared = i[keep], j[keep], shared[keep]
    o = shared / np.maximum(np.minimum(n_seen[i], n_seen[j]), 1.0)
    axes = np.stack([p.world_T_cam[:3, 2] for p in poses])
    theta = np.degrees(np.arccos(np.clip(np.einsum("nc,nc->n", axes[i], axes[j]), -1, 1)))
    usable = theta < 90.0
    i, j, o, theta = i[usable], j[usable], o[usable], theta[usable]
    score = o * (1.0 - theta / 90.0)
    cand = (o >= min_overlap) & (theta <= max_axis_angle_deg)
    chosen = _top_k(i[cand], j[cand], score[cand], V, neighbors)
    # groups the candidate pairs leave apart, then the best links across them
    g_all = csr_matrix((np.ones(len(chosen)), (chosen[:, 0], chosen[:, 1])), shape=(V, V))
    n_groups, label = connected_components(g_all, directed=False)
    bridges = np.zeros((0, 2), np.int64)
    if n_groups > 1 and bridge_neighbors > 0:
        cross = label[i] != label[j]
        bridges = _top_k(i[cross], j[cross], o[cross], V, bridge_neighbors)
    pairs = np.unique(np.concatenate([chosen, bridges]), axis=0) if V > 1 else chosen
    g = csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(V, V))
    n_final, final_label = connected_components(g, directed=False)
    sizes = sorted(np.bincount(label).tolist(), reverse=True)
    stats = {"rule": "co-visibility of planned cameras on the fused surface",
             "samples": int(n_samples), "pairs": int(len(pairs)),
             "candidate_pairs": int(cand.sum()), "bridge_pairs": int(len(bridges)),
             "photos_without_surface": int(np.sum(n_seen == 0)),
             "candidate_groups": int(n_groups), "candidate_group_sizes": sizes,
             "pair_graph_components": int(n_final),
             "pair_graph_component_sizes": sorted(np.bincount(final_label).tolist(),
                                                  reverse=True),
             "neighbors": neighbors, "bridge_neighbors": bridge_neighbors,
             "min_overlap": min_overlap, "max_axis_angle_deg": max_axis_angle_deg}
    return PairPlan(names=names, pairs=pairs, stats=stats)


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
