"""Compiled pair kernels against the numpy / scipy forms they replace (bit for bit)."""

from __future__ import annotations

import numpy as np

from skyplan.geometry.viewgraph import _incidence, _pairs
from skyplan.geometry.visibility import _pair_rays, pair_ranges


def _scipy_pairs(A, AT, rows):
    """The product the kernel replaces: scipy's ``A[rows] @ AT``, entries i < j in order."""
    sub = A if rows is None else A[rows]
    rid = np.arange(A.shape[0]) if rows is None else np.asarray(rows, np.int64)
    C = (sub @ AT).tocoo()
    r, c = rid[C.row.astype(np.int64)], C.col.astype(np.int64)
    up = r < c
    return r[up], c[up], np.rint(C.data[up]).astype(np.int64)


def test_upper_products_match_scipy_in_entries_and_order():
    rng = np.random.default_rng(3)
    n_views, n_samples = 400, 3000
    # each view sees a window of samples (neighbours share many), some random extras
    view, sample = [], []
    for v in range(n_views):
        s0 = rng.integers(0, n_samples - 200)
        s = np.unique(np.r_[s0 + rng.choice(200, 60, replace=False),
                            rng.integers(0, n_samples, 5)])
        view.append(np.full(len(s), v))
        sample.append(s)
    view, sample = np.concatenate(view), np.concatenate(sample)
    order = rng.permutation(len(view))                     # observation order is arbitrary
    A = _incidence(view[order], sample[order], n_views, n_samples)
    AT = A.T.tocsr()
    per = np.asarray(A.sum(axis=1)).ravel().astype(np.int64)
    for rows in (None, np.sort(rng.choice(n_views, 120, replace=False))):
        ref = _scipy_pairs(A, AT, rows)
        got = _pairs(A, AT, rows, per)
        assert len(ref[0]) > 1000
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_array_equal(a, b)
    # unsorted AT rows take the linear scan: the same entries in the same order
    ATu = AT.copy()
    for s in range(0, n_samples, 7):
        lo, hi = ATu.indptr[s], ATu.indptr[s + 1]
        ATu.indices[lo:hi] = ATu.indices[lo:hi][::-1]
    ATu.has_sorted_indices = False
    for a, b in zip(_pairs(A, ATu, None, per), _scipy_pairs(A, ATu, None), strict=True):
        np.testing.assert_array_equal(a, b)


def test_pair_rays_and_ranges_are_the_numpy_arithmetic():
    rng = np.random.default_rng(5)
    cams = rng.normal(scale=20.0, size=(300, 3))
    pts = rng.normal(scale=20.0, size=(5000, 3))
    view = rng.integers(0, 300, 200000).astype(np.int32)
    smp = rng.integers(0, 5000, 200000).astype(np.int32)
    v = pts[smp] - cams[view]
    r = np.sqrt(np.einsum("nc,nc->n", v, v))
    ray = -v / r[:, None]
    rays, lim = _pair_rays(cams, view, pts, smp, 0.1)
    np.testing.assert_array_equal(rays, np.concatenate([cams[view], -ray], axis=1)
                                  .astype(np.float32))
    np.testing.assert_array_equal(lim, r - 0.1)
    np.testing.assert_array_equal(pair_ranges(cams, view, pts, smp), np.linalg.norm(v, axis=1))
