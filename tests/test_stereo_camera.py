"""CameraIntrinsics: projection with distortion matches OpenCV, undistortion inverts it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handbridge.errors import CalibrationError
from handbridge.stereo import CameraIntrinsics, build_thesis_rig

DISTORTIONS = {
    "none": np.zeros(0),
    "plumb_bob": np.array([-0.172, 0.118, 0.0004, -0.0003, -0.021]),
    "rational": np.array([0.3, -0.1, 0.001, -0.0005, 0.02, 0.35, -0.05, 0.03]),
    "thin_prism": np.array([-0.2, 0.08, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001, -0.0005, 0.002, 0.0]),
}


def _camera(dist: np.ndarray) -> CameraIntrinsics:
    K = np.array([[822.0, 0.0, 402.3], [0.0, 821.2, 297.8], [0.0, 0.0, 1.0]])
    return CameraIntrinsics(K, dist, 800, 600)


def _points(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    z = rng.uniform(0.3, 2.0, n)
    x = rng.uniform(-0.45, 0.45, n) * z
    y = rng.uniform(-0.35, 0.35, n) * z
    return np.stack([x, y, z], axis=1)


def test_from_fovy_matches_the_renderer_convention() -> None:
    cam = CameraIntrinsics.from_fovy(60.0, 640, 480)
    assert cam.fx == pytest.approx(415.69219381653056, abs=1e-9)
    assert cam.fy == cam.fx
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    assert not cam.has_distortion
    assert cam.fov_deg[1] == pytest.approx(60.0)
    with pytest.raises(CalibrationError, match=r"fovy must be inside \(0, 180\)"):
        CameraIntrinsics.from_fovy(0.0, 640, 480)


@pytest.mark.parametrize("model", sorted(DISTORTIONS))
def test_project_matches_opencv(model: str, rng: np.random.Generator) -> None:
    import cv2

    cam = _camera(DISTORTIONS[model])
    X = _points(rng)
    ref, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), cam.K, DISTORTIONS[model])
    assert np.abs(cam.project(X) - ref.reshape(-1, 2)).max() < 1e-9


@pytest.mark.parametrize("model", sorted(DISTORTIONS))
def test_undistort_inverts_the_distortion(model: str, rng: np.random.Generator) -> None:
    cam = _camera(DISTORTIONS[model])
    X = _points(rng)
    uv = cam.project(X)
    ideal = cam.normalized_to_pixels(X[:, :2] / X[:, 2:], distort=False)
    assert np.abs(cam.undistort_points(uv) - ideal).max() < 1e-8
    rays = cam.rays(uv)
    assert np.abs(rays - X / np.linalg.norm(X, axis=1, keepdims=True)).max() < 1e-11


def test_points_behind_the_camera_project_to_nan() -> None:
    cam = CameraIntrinsics.from_fovy(60.0, 640, 480)
    uv = cam.project([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    assert np.isnan(uv[0]).all() and np.allclose(uv[1], [319.5, 239.5])


def test_in_image_and_scaled() -> None:
    cam = CameraIntrinsics.from_fovy(60.0, 640, 480)
    inside = cam.in_image([[-0.5, -0.5], [639.5, 479.5], [640.0, 10.0], [10.0, 10.0]], margin=0)
    assert inside.tolist() == [True, True, False, True]
    half = cam.scaled(0.5)
    assert half.size == (320, 240) and half.cx == 159.5 and half.fx == pytest.approx(cam.fx / 2)
    # a point projects to the same place in both, in the scaled pixel convention
    X = np.array([[0.1, -0.05, 0.7]])
    assert np.allclose((cam.project(X) + 0.5) / 2 - 0.5, half.project(X))
    with pytest.raises(CalibrationError, match="integral image size"):
        cam.scaled(0.33)


def test_records_round_trip_bit_exactly() -> None:
    cam = build_thesis_rig().left
    back = CameraIntrinsics.from_record(cam.to_record())
    assert np.array_equal(back.K, cam.K) and np.array_equal(back.dist, cam.dist)
    assert back.size == cam.size
    K_inv = cam.K_inv
    assert np.allclose(K_inv @ cam.K, np.eye(3), atol=1e-15)


@pytest.mark.parametrize(
    ("K", "dist", "size", "match"),
    [
        (np.eye(2), [], (640, 480), r"has shape \(2, 2\); want \(3, 3\)"),
        ([[-400, 0, 320], [0, 400, 240], [0, 0, 1]], [], (640, 480), "focal length must be > 0"),
        ([[400, 0, 320], [0, 0, 240], [0, 0, 1]], [], (640, 480), "fy = 0"),
        ([[400, 0, math.nan], [0, 400, 240], [0, 0, 1]], [], (640, 480), "not finite"),
        ([[400, 0, 320], [0, 400, 240], [0, 1, 1]], [], (640, 480), "last row"),
        ([[400, 2, 320], [0, 400, 240], [0, 0, 1]], [], (640, 480), "has skew"),
        (np.eye(3), [0.1, 0.2, 0.3], (640, 480), "3 distortion coefficients; valid counts"),
        (np.eye(3), [0.1, math.nan, 0, 0], (640, 480), "distortion coefficients are not finite"),
        (np.eye(3), [], (0, 480), "image width must be a positive integer"),
        (np.eye(3), [], (640, 480.5), "image height must be a positive integer"),
    ],
)
def test_bad_intrinsics_raise(K: object, dist: object, size: tuple, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        CameraIntrinsics(np.asarray(K, dtype=float), np.asarray(dist, dtype=float), *size)


def test_intrinsics_are_read_only() -> None:
    cam = CameraIntrinsics.from_fovy(60.0, 640, 480)
    with pytest.raises(ValueError, match="read-only"):
        cam.K[0, 0] = 1.0
