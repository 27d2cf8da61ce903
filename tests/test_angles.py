import numpy as np
import pytest

from skyplan.geometry.angles import (
    angles_from_direction,
    camera_rotation,
    direction_from_angles,
    heading_from_atan2,
)


@pytest.mark.parametrize("d, heading, pitch", [
    ((0, 1, 0), 0, 0), ((1, 0, 0), 90, 0), ((0, -1, 0), 180, 0), ((-1, 0, 0), 270, 0),
    ((0, 1, -1), 0, -45), ((0, 0, -1), None, -90),
])
def test_heading_convention(d, heading, pitch):
    h, p = angles_from_direction(np.array(d, float))
    if heading is not None:
        assert h == pytest.approx(heading)
    assert p == pytest.approx(pitch)


def test_roundtrip_and_atan2():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h, p = angles_from_direction(d)
    assert np.allclose(direction_from_angles(h, p), d)
    # the paper's atan2(dy, dx) yaw converts to the same heading
    assert np.allclose(heading_from_atan2(np.arctan2(d[:, 1], d[:, 0])), h)


def test_camera_rotation_is_opencv():
    R = camera_rotation(90.0, -30.0)  # looking east, tilted down
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1)
    assert np.allclose(R[:, 2], direction_from_angles(90.0, -30.0))
    assert R[2, 1] < 0  # image y (down) points down in the world
    assert R[2, 0] == pytest.approx(0)  # no roll
