"""handbridge.transforms: rotations and rigid transforms, round trips and checks."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import HandbridgeError, RenderError
from handbridge.transforms import (
    check_transform,
    invert_transform,
    matrix_from_axis_angle,
    matrix_from_euler_xyz_deg,
    matrix_from_quat,
    matrix_from_rotvec,
    quat_from_matrix,
    rotation_angle_deg,
    rotvec_from_matrix,
    skew,
    transform_from,
)


def _rotvecs(rng: np.random.Generator, n: int) -> np.ndarray:
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0.0, 3.0, size=(n, 1))  # angles below pi


def test_rotvec_round_trip_and_axis_angle() -> None:
    rng = np.random.default_rng(0)
    v = _rotvecs(rng, 50)
    R = matrix_from_rotvec(v)  # (50, 3, 3)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotvec_from_matrix(R), v, atol=1e-9)
    angle = np.linalg.norm(v[0])
    np.testing.assert_allclose(matrix_from_axis_angle(v[0] * 7.0, angle), R[0], atol=1e-12)
    assert matrix_from_axis_angle((0, 0, 1), np.zeros((4, 2))).shape == (4, 2, 3, 3)
    np.testing.assert_allclose(matrix_from_rotvec(np.zeros(3)), np.eye(3))
    assert rotation_angle_deg(R[0]) == pytest.approx(np.degrees(angle))


def test_skew_is_the_cross_product() -> None:
    a, b = np.array([0.3, -1.2, 2.0]), np.array([1.0, 0.5, -0.25])
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))


def test_quaternion_round_trip_and_sign() -> None:
    rng = np.random.default_rng(1)
    for R in matrix_from_rotvec(_rotvecs(rng, 30)):
        q = quat_from_matrix(R)
        assert q[0] >= 0.0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(matrix_from_quat(q), R, atol=1e-12)
        np.testing.assert_allclose(matrix_from_quat(-3.0 * q), R, atol=1e-12)
    # about x by 90 degrees: (cos 45, sin 45, 0, 0)
    q = quat_from_matrix(matrix_from_axis_angle((1, 0, 0), np.pi / 2))
    np.testing.assert_allclose(q, [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0], atol=1e-12)


def test_euler_xyz_is_rz_ry_rx() -> None:
    R = matrix_from_euler_xyz_deg(10.0, -20.0, 30.0)
    want = (
        matrix_from_axis_angle((0, 0, 1), np.radians(30.0))
        @ matrix_from_axis_angle((0, 1, 0), np.radians(-20.0))
        @ matrix_from_axis_angle((1, 0, 0), np.radians(10.0))
    )
    np.testing.assert_allclose(R, want, atol=1e-12)


def test_transform_from_and_invert() -> None:
    rng = np.random.default_rng(2)
    R = matrix_from_rotvec(_rotvecs(rng, 5))
    p = rng.normal(size=(5, 3))
    a_to_b = transform_from(R, p)  # (5, 4, 4)
    assert a_to_b.shape == (5, 4, 4)
    np.testing.assert_allclose(a_to_b[:, 3], np.broadcast_to([0, 0, 0, 1.0], (5, 4)))
    np.testing.assert_allclose(
        invert_transform(a_to_b) @ a_to_b, np.broadcast_to(np.eye(4), (5, 4, 4)), atol=1e-12
    )
    np.testing.assert_allclose(invert_transform(a_to_b[0]), np.linalg.inv(a_to_b[0]), atol=1e-12)
    assert transform_from(np.eye(3), p).shape == (5, 4, 4)  # one rotation, five positions


def test_check_transform_names_the_problem() -> None:
    good = transform_from(matrix_from_axis_angle((0, 1, 0), 0.3), (0.1, 0.2, 0.3))
    np.testing.assert_array_equal(check_transform(good, "hand_to_world"), good)
    bad = {
        r"hand_to_world must be a finite \(4, 4\)": np.eye(3),
        "not a proper rotation": np.diag([1.0, 1.0, -1.0, 1.0]),
        r"last row must be \(0, 0, 0, 1\)": np.vstack([np.eye(4)[:3], [0.0, 0.0, 0.1, 1.0]]),
    }
    for message, matrix in bad.items():
        with pytest.raises(RenderError, match=message):
            check_transform(matrix, "hand_to_world", RenderError)
    with pytest.raises(HandbridgeError, match="finite"):
        check_transform(np.full((4, 4), np.nan), "pose")
