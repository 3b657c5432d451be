import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from core.frames import (
    frame_from_transform,
    matrix_from_rpy_rad,
    rotation_error_rad,
    transform_from_frame,
)


@given(st.floats(-179, 179), st.floats(-89, 89), st.floats(-179, 179))
def test_rpy_round_trip(rx, ry, rz):
    frame = np.array([1.0, -2.0, 3.0, rx, ry, rz])
    np.testing.assert_allclose(frame_from_transform(transform_from_frame(frame)), frame, atol=1e-7)


def test_rpy_order_is_rz_ry_rx():
    rx, ry, rz = 0.3, -0.2, 0.9

    def R(axis, t):
        c, s = np.cos(t), np.sin(t)
        return {
            "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
        }[axis]

    expected = R("z", rz) @ R("y", ry) @ R("x", rx)
    np.testing.assert_allclose(matrix_from_rpy_rad(np.array([rx, ry, rz])), expected, atol=1e-15)


def test_rotation_error_is_base_frame_small_angle():
    base = matrix_from_rpy_rad(np.array([0.4, 0.1, -0.7]))
    dphi = np.array([1e-4, -2e-4, 3e-4])
    skew = np.array([[0, -dphi[2], dphi[1]], [dphi[2], 0, -dphi[0]], [-dphi[1], dphi[0], 0]])
    measured = (np.eye(3) + skew) @ base
    u, _, vt = np.linalg.svd(measured)  # back onto SO(3)
    np.testing.assert_allclose(rotation_error_rad(u @ vt, base), dphi, atol=1e-10)
