"""The procedural solid texture: deterministic, seed-dependent, non-repeating, contrasty."""

from __future__ import annotations

import numpy as np

from skyplan.scenes.texture import albedo


def _line(n: int = 4000, step: float = 0.005) -> np.ndarray:
    x = np.arange(n) * step
    return np.stack([x, 0.3 * x + 1.0, np.full(n, 0.7)], axis=1)


def test_albedo_deterministic_range_and_seed():
    p = np.random.default_rng(1).uniform(-20, 20, (5000, 3))
    a = albedo(p, 3)
    assert a.shape == (5000, 3) and a.dtype == np.float32
    assert a.min() >= 0.0 and a.max() <= 1.0
    assert np.array_equal(a, albedo(p, 3))
    assert np.array_equal(a[100:200], albedo(p[100:200], 3))  # per-point, order-independent
    b = albedo(p, 4)
    assert np.abs(a - b).mean() > 0.1  # another seed is another texture
    assert a.std(axis=0).min() > 0.15  # colourful, not grey
    assert np.abs(a[:, 0] - a[:, 1]).mean() > 0.05  # channels differ: colour, not grey


def test_albedo_has_local_contrast_at_centimetre_scale():
    lum = albedo(_line(), 0).mean(axis=1)
    # neighbours 1 cm apart differ noticeably (SIFT needs contrast at the pixel footprint)
    d1 = np.abs(np.diff(lum[::2]))
    assert np.median(d1) > 0.01
    # patches do not repeat: a 20 cm window correlates poorly with every shifted window
    w = lum[:40] - lum[:40].mean()
    corr = [np.corrcoef(w, lum[s:s + 40])[0, 1] for s in range(40, len(lum) - 40, 7)]
    assert max(corr) < 0.95


def test_albedo_footprint_filter_removes_fine_detail():
    p = _line()
    sharp = albedo(p, 0).mean(axis=1)
    blurred = albedo(p, 0, footprint_m=0.05).mean(axis=1)
    hf = lambda v: np.abs(np.diff(v)).mean()  # noqa: E731
    assert hf(blurred) < 0.5 * hf(sharp)
    # coarse structure is kept: both agree once smoothed over 40 cm
    box = np.ones(80) / 80
    smooth = [np.convolve(v, box, mode="valid") for v in (sharp, blurred)]
    assert np.corrcoef(*smooth)[0, 1] > 0.6
