"""The compiled distance transform and grid morphology against scipy.ndimage."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from skyplan.geometry.edt import dilate26, distance_to_false, erode6


@pytest.mark.parametrize("shape,p", [((7, 9, 11), 0.9), ((40, 30, 50), 0.995),
                                     ((1, 5, 1), 0.5), ((3, 64, 2), 0.999)])
def test_distance_and_morphology_match_scipy(shape, p):
    rng = np.random.default_rng(sum(shape))
    m = rng.random(shape) < p
    m.flat[rng.integers(m.size)] = False  # at least one target
    for vs in (0.25, 0.3):
        want = ndimage.distance_transform_edt(m, sampling=vs).astype(np.float32)
        assert np.array_equal(distance_to_false(m, vs), want)
    face = ndimage.generate_binary_structure(3, 1)
    assert np.array_equal(erode6(m), ndimage.binary_erosion(m, face, border_value=0))
    assert np.array_equal(dilate26(~m), ndimage.binary_dilation(~m, np.ones((3, 3, 3), bool)))


def test_distance_of_a_single_target_is_euclidean():
    m = np.ones((9, 8, 7), bool)
    m[2, 3, 4] = False
    i, j, k = np.indices(m.shape)
    want = 0.5 * np.sqrt((i - 2) ** 2 + (j - 3) ** 2 + (k - 4) ** 2)
    assert np.allclose(distance_to_false(m, 0.5), want, atol=1e-6)
