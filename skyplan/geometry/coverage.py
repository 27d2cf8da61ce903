"""Coverage (the algorithm of `skyplan coverage`): how well viewpoints cover a surface, and
how reconstructable it is.

:func:`coverage_on_mesh` takes any :class:`ViewpointSet` (ours or a baseline's) and a mesh,
samples the mesh by area, and counts for each sample the *valid* views: in frame, unoccluded
(batched ray cast against that mesh), incidence ≤ ``planning.incidence_max_deg`` and GSD ≤
``gsd_max_factor`` × target. Reconstructability is h(s) of Smith et al. 2018 ("Aerial path
planning for urban scene reconstruction"): for each pair of views i<j that see s (θ < 85°,
d < d_max, unoccluded, in frame), with α the angle between the rays,

    w1 = σ(α; π/16, 32), w3 = 1 − σ(α; π/4, 8), w2 = 1 − max(d_i, d_j)/d_max,
    q_ij = w1 · w2 · w3 · cos(max(θ_i, θ_j)),   h(s) = Σ q_ij,

with σ(x; x0, k) = 1 / (1 + exp(−k (x − x0))).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from skyplan.config import SkyplanConfig
from skyplan.formats.viewpoints import ViewpointSet
from skyplan.geometry.angles import direction_from_angles
from skyplan.geometry.jit import nb
from skyplan.geometry.sampling import sample_mesh_area
from skyplan.geometry.selection import _pair_q
from skyplan.geometry.target import in_target
from skyplan.geometry.viewgraph import LinkRule
from skyplan.geometry.viewgraph import build as build_view_graph
from skyplan.geometry.visibility import (
    camera_rotations,
    observations,
    probe_poses,
    raycasting_scene,
)

SMITH_THETA_MAX_DEG = 85.0
CEILING_STRIDE = 4  # the geometric ceiling is probed on every 4th coverage sample
INC_EDGES = [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]


PAIR_CHUNK = 1 << 22  # pairs summed per partial sum (the order h(s) is accumulated in)


@nb.njit(cache=True)
def _h_sums(starts, r, d, c, d_max, chunk):
    """h per group of observations ``starts[g]:starts[g + 1]`` (one sample's): Σ q over its
    pairs a < b in row order, summed as partial sums of ``chunk`` consecutive pairs (of all
    groups' pairs in order) added one after another."""
    h = np.zeros(len(starts) - 1)
    k = 0
    for g in range(len(starts) - 1):
        lo, hi = starts[g], starts[g + 1]
        tot, acc = 0.0, 0.0
        for a in range(lo, hi):
            for b in range(a + 1, hi):
                if k % chunk == 0:
                    tot += acc
                    acc = 0.0
                cos_a = r[a, 0] * r[b, 0] + r[a, 1] * r[b, 1] + r[a, 2] * r[b, 2]
                acc += _pair_q(cos_a, max(d[a], d[b]), min(c[a], c[b]), d_max)
                k += 1
        h[g] = tot + acc
    return h


def reconstructability(sample: np.ndarray, ray: np.ndarray, rng: np.ndarray,
                       cos_theta: np.ndarray, d_max: float, n_samples: int) -> np.ndarray:
    """h(s) per sample from its valid observations (Smith et al. 2018): a compiled loop
    over each sample's view pairs (cos θ of the pair = the smaller cosine, the larger
    range), no pair arrays."""
    order = np.argsort(sample, kind="stable")
    s = np.asarray(sample)[order]
    h = np.zeros(n_samples)
    if len(s) == 0:
        return h
    first = np.flatnonzero(np.r_[True, s[1:] != s[:-1]])
    starts = np.r_[first, len(s)].astype(np.int64)
    h[s[first]] = _h_sums(starts, np.ascontiguousarray(ray[order], float),
                          np.ascontiguousarray(rng[order], float),
                          np.ascontiguousarray(cos_theta[order], float), float(d_max),
                          PAIR_CHUNK)
    return h


def photo_overlaps(view: np.ndarray, sample: np.ndarray, positions: np.ndarray,
                   R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Front and side overlap of each photo with its best neighbour on the surface.

    Overlap(i, j) = share of the samples photo i validly sees that photo j sees too. A
    neighbour displaced mostly along photo i's image y axis (the footprint height, the
    direction ``overlap_front`` applies to in the stand-off spacing) is a *front* neighbour,
    mostly along image x a *side* one. Returns (front, side), each (V,), 0 without one.
    """
    from scipy import sparse

    V = len(positions)
    front, side = np.zeros(V), np.zeros(V)
    if len(view) == 0:
        return front, side
    A = sparse.csr_matrix((np.ones(len(view)), (view, sample)),
                          shape=(V, int(sample.max()) + 1))
    C = (A @ A.T).tocoo()
    own = np.asarray(A.sum(axis=1)).ravel()
    i, j, c = C.row, C.col, C.data
    m = i != j
    i, j, c = i[m], j[m], c[m]
    d = positions[j] - positions[i]
    x = np.einsum("nc,nc->n", d, R[i, :, 0])
    y = np.einsum("nc,nc->n", d, R[i, :, 1])
    ov = c / np.maximum(own[i], 1)
    is_front = np.abs(y) > np.abs(x)
    np.maximum.at(front, i[is_front], ov[is_front])
    np.maximum.at(side, i[~is_front], ov[~is_front])
    return front, side


def bridge_effect(graph, viewpoints: ViewpointSet) -> dict[str, Any]:
    """The view graph's components without the plan's bridge views (``meta.bridge_ids``,
    written by `skyplan viewpoints`): what bridging joined on this surface."""
    from skyplan.geometry.viewgraph import induced

    ids = set(int(i) for i in viewpoints.meta.get("bridge_ids", []) or [])
    is_bridge = np.array([v.id in ids for v in viewpoints.viewpoints], bool)
    sizes = induced(graph, ~is_bridge).components()[1]
    return {"bridge_views": int(is_bridge.sum()),
            "components_without_bridges": int(len(sizes)),
            "component_sizes_without_bridges": sizes.tolist()[:20]}


def _frac(w: np.ndarray, mask: np.ndarray) -> float:
    tot = float(w.sum())
    return float(w[mask].sum() / tot) if tot > 0 else 0.0


def _target_samples(vertices: np.ndarray, triangles: np.ndarray, n: int, cfg: SkyplanConfig
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """About ``n`` area samples of the mesh within ``viewpoints.target_bounds_xy`` (all of
    it when unset): the mesh sampled more densely by the target's share of its area (by
    triangle centroid), then the samples outside the rectangle dropped."""
    if cfg.viewpoints.target_bounds_xy is None or not len(triangles):
        return sample_mesh_area(vertices, triangles, n, seed=cfg.seed)
    tv = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]), axis=1)
    share = area[in_target(tv.mean(axis=1), cfg)].sum() / max(area.sum(), 1e-12)
    pts, tri, nrm, w_area = sample_mesh_area(vertices, triangles,
                                             int(np.ceil(n / max(share, 0.01))), seed=cfg.seed)
    keep = in_target(pts, cfg)
    return pts[keep], tri[keep], nrm[keep], w_area


def coverage_on_mesh(vertices: np.ndarray, triangles: np.ndarray, labels: np.ndarray | None,
                     label_names: list[str] | None, viewpoints: ViewpointSet,
                     cfg: SkyplanConfig, n_samples: int | None = None,
                     return_samples: bool = False, vm=None) -> dict[str, Any]:
    """Coverage and reconstructability of ``viewpoints`` on a mesh (contract 6).

    Uses the camera that ``viewpoints`` declares; the GSD target and limits, incidence limit
    and k come from ``cfg.planning``. Triangles labelled with a hidden region
    (``skyplan.scenes.HIDDEN_LABELS``, faces that only close the solids) are not sampled but
    still occlude; so does the surface outside ``viewpoints.target_bounds_xy`` (a block's
    margin), where no sample is kept. With ``return_samples`` the per-sample arrays are
    returned under ``"_samples"`` (points, normals, area weight, counts, h). With the
    occupancy map ``vm`` each region is also measured against its own *geometric ceiling*:
    the area fraction seen by ≥ k valid probe poses (on every ``CEILING_STRIDE``-th sample)
    (:func:`skyplan.geometry.visibility.probe_poses`: safe, gimbal-reachable, unoccluded
    cameras in the incidence cone, safety distance to GSD range), reported as
    ``ceiling_ge3`` and ``frac_ge3_of_ceiling``.
    """
    pl, vc = cfg.planning, cfg.viewpoints
    cam = viewpoints.camera
    n = int(n_samples or vc.coverage_samples)
    from skyplan.scenes import HIDDEN_LABELS

    tri_idx = np.arange(len(triangles))
    if labels is not None and label_names:
        hidden = [label_names.index(h) for h in HIDDEN_LABELS if h in label_names]
        tri_idx = tri_idx[~np.isin(np.asarray(labels), hidden)]       # closing-only faces
    pts, tri, nrm, w_area = _target_samples(vertices, np.asarray(triangles)[tri_idx], n, cfg)
    tri = tri_idx[tri]
    w = np.full(len(pts), w_area)
    k = pl.min_views
    gsd_lim = pl.gsd_max_factor * pl.gsd_m
    r_gsd = gsd_lim * cam.focal_mm * 1e-3 / cam.pixel_pitch_m     # farthest range within GSD
    d_max = (vc.reconstructability_dmax_factor * cam.distance_for_gsd(pl.gsd_m)
             if vc.reconstructability_dmax_factor > 0 else r_gsd)
    vps = viewpoints.viewpoints
    count = np.zeros(len(pts), np.int64)
    h = np.zeros(len(pts))
    ov_front = ov_side = np.zeros(len(vps))
    seen_pairs = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    best_gsd = np.full(len(pts), np.inf)
    inc_counts = np.zeros(len(INC_EDGES) - 1, np.int64)
    graph = None
    scene = raycasting_scene(vertices, triangles) if len(pts) else None
    if vps and len(pts):
        pos = viewpoints.positions
        yaw = np.array([v.yaw_deg for v in vps])
        pitch = np.array([v.pitch_deg for v in vps])
        obs = observations(pos, yaw, pitch, cam, pts, nrm, max(d_max, r_gsd),
                           SMITH_THETA_MAX_DEG - 1e-9, scene,
                           occlusion_tol=0.01 + 1e-3 * max(d_max, r_gsd))
        # (the sample lies on the mesh itself: a hit that close before it is the target)
        gsd = obs.range_m * cam.pixel_pitch_m / (cam.focal_mm * 1e-3)
        np.minimum.at(best_gsd, obs.sample, gsd)
        valid = ((obs.cos_inc >= math.cos(math.radians(pl.incidence_max_deg)) - 1e-9)
                 & (gsd <= gsd_lim * (1 + 1e-9)))
        count = np.bincount(obs.sample[valid], minlength=len(pts))
        ov_front, ov_side = photo_overlaps(obs.view[valid], obs.sample[valid], pos,
                                           camera_rotations(yaw, pitch))
        seen_pairs = (obs.view[valid], obs.sample[valid])
        inc = np.degrees(np.arccos(np.clip(obs.cos_inc[valid], -1, 1)))
        inc_counts = np.histogram(inc, bins=INC_EDGES)[0]
        sm = obs.range_m < d_max
        h = reconstructability(obs.sample[sm], obs.ray[sm], obs.range_m[sm], obs.cos_inc[sm],
                               d_max, len(pts))
        # the view graph over the valid observations (the same visibility rule as the planner)
        vg = build_view_graph(pos, direction_from_angles(yaw, pitch), obs.view[valid],
                              obs.sample[valid], obs.range_m[valid], len(pts),
                              LinkRule.from_config(cfg), w_area)
        graph = vg.summary(viewpoints.ids)
        graph.update(bridge_effect(vg, viewpoints))
    ceiling = None
    probed = np.zeros(len(pts), bool)
    if vm is not None and len(pts):
        # the dense probe (1 024 probes per point) on every CEILING_STRIDE-th sample: the
        # samples are area-uniform, so the subset estimates each region's share alike
        probed[::CEILING_STRIDE] = True
        sub = np.flatnonzero(probed)
        pi, _, _ = probe_poses(pts[sub], nrm[sub], vm, scene, cfg)
        ceiling = np.zeros(len(pts), bool)
        ceiling[sub] = np.bincount(pi, minlength=len(sub)) >= k
    g_edges = [0.0] + [pl.gsd_m * f for f in (0.5, 0.75, 1.0, 1.25)] + [gsd_lim, 2 * gsd_lim]
    g_edges = sorted(set(g_edges)) + [math.inf]
    seen = np.isfinite(best_gsd)
    g_counts = np.histogram(best_gsd[seen], bins=g_edges)[0]
    out: dict[str, Any] = {
        "area_m2": round(float(w.sum()), 4), "n_samples": int(len(pts)), "k": k,
        "frac_ge1": _frac(w, count >= 1), "frac_ge3": _frac(w, count >= k),
        "frac_h_ge3": _frac(w, h >= 3.0),
        "mean_views": float(np.average(count, weights=w)) if len(pts) else 0.0,
        "mean_h": float(np.average(h, weights=w)) if len(pts) else 0.0,
        "d_max_m": round(d_max, 4), "n_viewpoints": len(vps),
        "gsd_hist": {"bin_edges_m": [e if math.isfinite(e) else None for e in g_edges],
                     "counts": g_counts.tolist(),
                     "what": "finest GSD per sample over views in frame, unoccluded, θ<85°"},
        "incidence_hist": {"bin_edges_deg": INC_EDGES, "counts": inc_counts.tolist(),
                           "what": "incidence of valid observations"},
        "view_graph": graph,
    }
    if labels is not None and label_names:
        lab = np.asarray(labels)[tri]
        per = {}
        for li, name in enumerate(label_names):
            m = lab == li
            if name in HIDDEN_LABELS:
                continue
            if not m.any():
                continue
            per[name] = {"area_m2": round(float(w[m].sum()), 4),
                         "frac_ge1": _frac(w[m], count[m] >= 1),
                         "frac_ge3": _frac(w[m], count[m] >= k),
                         "frac_h_ge3": _frac(w[m], h[m] >= 3.0)}
            mp = m & probed
            if ceiling is not None and mp.any():
                cf = _frac(w[mp], ceiling[mp])
                per[name]["ceiling_ge3"] = cf
                per[name]["frac_ge3_of_ceiling"] = (_frac(w[mp], (count[mp] >= k) & ceiling[mp])
                                                    / cf if cf > 0 else None)
        # overlaps per region: a photo belongs where most of its valid samples lie
        L = len(label_names)
        pv, ps = seen_pairs
        photo_lab = np.full(len(vps), -1)
        if len(pv):
            votes = np.bincount(pv * L + lab[ps], minlength=len(vps) * L).reshape(-1, L)
            photo_lab = np.where(votes.sum(1) > 0, votes.argmax(1), -1)
        for li, name in enumerate(label_names):
            m = photo_lab == li
            if name in per and m.any():
                per[name]["photos"] = int(m.sum())
                per[name]["overlap_front_median"] = float(np.median(ov_front[m]))
                per[name]["overlap_side_median"] = float(np.median(ov_side[m]))
                per[name]["overlap_met_frac"] = float(np.mean(
                    (ov_front[m] >= pl.overlap_front) & (ov_side[m] >= pl.overlap_side)))
        out["per_region"] = per
    if ceiling is not None:
        out["ceiling_ge3"] = _frac(w[probed], ceiling[probed])
    if len(vps):
        out["overlap"] = {
            "front_median": float(np.median(ov_front)), "side_median": float(np.median(ov_side)),
            "met_frac": float(np.mean((ov_front >= pl.overlap_front)
                                      & (ov_side >= pl.overlap_side))),
            "asked": [pl.overlap_front, pl.overlap_side],
            "what": "per photo, the share of its valid samples its best front (image-y) and "
                    "side (image-x) neighbour also sees"}
    if return_samples:
        out["_samples"] = {"points": pts, "normals": nrm, "weight": w, "count": count, "h": h,
                           "best_gsd": best_gsd}
    return out
