"""StereoRig geometry: epipolar constraint, triangulation accuracy and noise, rectification."""

from __future__ import annotations

import math

import numpy as np
import pytest

import handbridge.stereo as stereo
from handbridge.errors import CalibrationError
from handbridge.stereo import (
    CameraIntrinsics,
    StereoRig,
    build_default_rig,
    build_thesis_rig,
    default_rig,
    optimal_correction,
    rotation_angle_deg,
)
from handbridge.stereo.defaults import DEFAULT_RIG_FILE, THESIS_RIG_FILE

RIGS = {"default": build_default_rig, "thesis": build_thesis_rig}


def _scene(rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    """Points in front of both cameras, 0.3-1.5 m deep [m] (left frame)."""
    z = rng.uniform(0.3, 1.5, n)
    return np.stack([rng.uniform(-0.3, 0.3, n) * z, rng.uniform(-0.25, 0.25, n) * z, z], axis=1)


def test_public_names_exist() -> None:
    missing = [name for name in stereo.__all__ if not hasattr(stereo, name)]
    assert not missing
    assert stereo.StereoFrame.__module__ == "handbridge.stereo.frame"


def test_default_rig_file_matches_the_rig_built_in_code() -> None:
    assert DEFAULT_RIG_FILE.is_file()
    built = build_default_rig()
    assert StereoRig.load(DEFAULT_RIG_FILE).allclose(built, atol_px=0.0, atol_m=0.0)
    rig = default_rig()
    assert rig.allclose(built)
    assert rig.left.size == (640, 480)
    assert rig.left.fx == pytest.approx(415.69, abs=0.005)
    assert np.array_equal(rig.R, np.eye(3)) and np.allclose(rig.T, [-0.12, 0, 0])
    assert np.allclose(rig.right_center, [0.12, 0, 0])
    assert not rig.left.has_distortion and not rig.right.has_distortion


def test_thesis_rig_file_matches_and_is_800x600() -> None:
    rig = StereoRig.load(THESIS_RIG_FILE)
    assert rig.allclose(build_thesis_rig())
    assert rig.left.size == rig.right.size == (800, 600)
    assert rig.left.has_distortion and 0.5 < rotation_angle_deg(rig.R) < 3


@pytest.mark.parametrize("name", sorted(RIGS))
def test_projected_points_satisfy_the_epipolar_constraint(
    name: str, rng: np.random.Generator
) -> None:
    rig = RIGS[name]()
    X = _scene(rng)
    ul, ur = rig.project(X)
    il, ir = rig.undistort(ul, ur)
    hl = np.c_[il, np.ones(len(il))]
    hr = np.c_[ir, np.ones(len(ir))]
    # x_R^T F x_L = 0, relative to |x_R| |F| |x_L| (F has unit norm)
    residual = np.einsum("ij,jk,ik->i", hr, rig.fundamental, hl)
    scale = np.linalg.norm(hr, axis=1) * np.linalg.norm(hl, axis=1)
    assert np.abs(residual / scale).max() < 1e-15
    # the same in normalised coordinates with E
    xl = np.c_[X[:, :2] / X[:, 2:], np.ones(len(X))]
    Xr = rig.to_right(X)
    xr = np.c_[Xr[:, :2] / Xr[:, 2:], np.ones(len(X))]
    assert np.abs(np.einsum("ij,jk,ik->i", xr, rig.essential, xl)).max() < 1e-14
    assert rig.epipolar_distance(ul, ur).max() < 1e-8
    assert rig.epipolar_distance(ul, ur, symmetric=True).max() < 1e-8


def test_fundamental_matches_opencv_formula() -> None:
    rig = build_thesis_rig()
    E = rig.essential
    t = rig.T
    assert np.allclose(E, np.cross(t, rig.R.T).T)  # [t]x R column by column
    F = np.linalg.inv(rig.right.K).T @ E @ np.linalg.inv(rig.left.K)
    assert np.allclose(rig.fundamental, F / np.linalg.norm(F), atol=1e-15)
    # the epipoles are the null vectors of F
    e_left = rig.left.K @ rig.right_center
    e_right = rig.right.K @ rig.T
    assert np.abs(rig.fundamental @ e_left).max() < 1e-12 * np.linalg.norm(e_left)
    assert np.abs(rig.fundamental.T @ e_right).max() < 1e-12 * np.linalg.norm(e_right)


def test_epipolar_lines_in_both_directions(rng: np.random.Generator) -> None:
    rig = build_thesis_rig()
    X = _scene(rng, 50)
    ul, ur = rig.project(X)
    il, ir = rig.undistort(ul, ur)
    lr = rig.epipolar_lines_right(ul)
    ll = rig.epipolar_lines_left(ur)
    assert np.allclose(np.hypot(lr[:, 0], lr[:, 1]), 1.0)
    assert np.abs(np.einsum("ij,ij->i", lr, np.c_[ir, np.ones(50)])).max() < 1e-8
    assert np.abs(np.einsum("ij,ij->i", ll, np.c_[il, np.ones(50)])).max() < 1e-8
    # a right point moved 3 px across its line is 3 px away
    moved = ir + 3.0 * lr[:, :2]
    d = rig.epipolar_distance(
        ul, rig.right.normalized_to_pixels(rig.right.pixels_to_normalized(moved, undistort=False))
    )
    assert np.allclose(d, 3.0, atol=1e-6)


def test_epipolar_distance_matrix_matches_pairwise(rng: np.random.Generator) -> None:
    rig = build_thesis_rig()
    ul, _ = rig.project(_scene(rng, 37))
    _, ur = rig.project(_scene(rng, 23))
    D = rig.epipolar_distance_matrix(ul, ur)
    assert D.shape == (37, 23)
    for i in (0, 11, 36):
        assert np.allclose(D[i], rig.epipolar_distance(np.repeat(ul[i : i + 1], 23, 0), ur))


@pytest.mark.parametrize("name", sorted(RIGS))
@pytest.mark.parametrize("method", ["optimal", "linear", "midpoint"])
def test_triangulate_inverts_project(name: str, method: str, rng: np.random.Generator) -> None:
    rig = RIGS[name]()
    X = _scene(rng)
    got = rig.triangulate(*rig.project(X), method=method)
    assert got.shape == X.shape
    assert np.abs(got - X).max() < 1e-9


def test_triangulate_validates() -> None:
    rig = build_default_rig()
    with pytest.raises(CalibrationError, match="unknown triangulation method 'dlt'; valid:"):
        rig.triangulate([[1.0, 2.0]], [[1.0, 2.0]], method="dlt")
    with pytest.raises(CalibrationError, match="2 left pixels but 1 right pixels"):
        rig.triangulate([[1.0, 2.0], [3.0, 4.0]], [[1.0, 2.0]])
    with pytest.raises(CalibrationError, match=r"uv_left must have shape \(N, 2\)"):
        rig.triangulate(np.zeros((3, 3)), np.zeros((3, 2)))
    # a single pair works, as (2,) arrays
    X = np.array([0.05, -0.02, 0.6])
    ul, ur = rig.project(X)
    assert np.allclose(rig.triangulate(ul[0], ur[0]), X[None])
    # parallel rays (equal pixels in a parallel rig): a point at infinity, NaN not garbage
    assert np.isnan(rig.triangulate([[320.0, 240.0]], [[320.0, 240.0]], method="linear")).all()
    assert np.isnan(rig.triangulate([[320.0, 240.0]], [[320.0, 240.0]], method="midpoint")).all()


@pytest.mark.parametrize("depth", [0.4, 0.7, 1.2])
def test_depth_noise_follows_the_stereo_formula(depth: float, rng: np.random.Generator) -> None:
    rig = build_default_rig()
    n = 20000
    X = np.stack(
        [rng.uniform(-0.1, 0.1, n) * depth, rng.uniform(-0.1, 0.1, n) * depth, np.full(n, depth)],
        axis=1,
    )
    ul, ur = rig.project(X)
    sigma = 0.5
    got = rig.triangulate(ul + rng.normal(0, sigma, ul.shape), ur + rng.normal(0, sigma, ur.shape))
    err = got[:, 2] - depth
    expected = depth**2 / (rig.left.fx * rig.baseline) * math.sqrt(2) * sigma
    assert float(rig.depth_std(depth, math.sqrt(2) * sigma)) == pytest.approx(expected)
    assert np.std(err) == pytest.approx(expected, rel=0.10)
    # lateral error is much smaller than depth error (thesis ch. 6: z much worse than x, y)
    assert np.std(got[:, 0] - X[:, 0]) < 0.5 * np.std(err)


def test_optimal_correction_is_the_least_squares_solution(rng: np.random.Generator) -> None:
    from scipy.optimize import minimize

    rig = build_thesis_rig()
    F = rig.fundamental
    ul, ur = rig.undistort(*rig.project(_scene(rng, 12)))
    ul = ul + rng.normal(0, 2.0, ul.shape)
    ur = ur + rng.normal(0, 2.0, ur.shape)
    cl, cr = optimal_correction(F, ul, ur)
    hl, hr = np.c_[cl, np.ones(12)], np.c_[cr, np.ones(12)]
    assert np.abs(np.einsum("ij,jk,ik->i", hr, F, hl)).max() < 1e-13
    cost = np.sum((cl - ul) ** 2 + (cr - ur) ** 2, axis=1)
    for i in range(12):

        def constraint(p: np.ndarray, i: int = i) -> float:
            return float(np.r_[p[2:], 1] @ F @ np.r_[p[:2], 1]) * 1e6

        start = np.r_[ul[i], ur[i]]
        res = minimize(
            lambda p, s=start: float(np.sum((p - s) ** 2)),
            start,
            constraints=[{"type": "eq", "fun": constraint}],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 200},
        )
        assert res.success
        assert cost[i] <= res.fun + 1e-9
        assert cost[i] == pytest.approx(res.fun, rel=1e-6, abs=1e-10)


def test_optimal_beats_linear_under_noise(rng: np.random.Generator) -> None:
    rig = build_thesis_rig()
    X = _scene(rng, 5000)
    ul, ur = rig.project(X)
    nl, nr = ul + rng.normal(0, 1.0, ul.shape), ur + rng.normal(0, 1.0, ur.shape)
    errs = {
        m: np.linalg.norm(rig.triangulate(nl, nr, m) - X, axis=1) for m in ("optimal", "linear")
    }
    assert np.mean(errs["optimal"] ** 2) <= np.mean(errs["linear"] ** 2) * 1.001
    rep_opt = rig.reprojection_error(rig.triangulate(nl, nr, "optimal"), nl, nr)
    rep_mid = rig.reprojection_error(rig.triangulate(nl, nr, "midpoint"), nl, nr)
    assert rep_opt.rms < rep_mid.rms
    # 4 coordinates, 3 unknowns: one unit of chi^2 per point, spread over 2 image points
    assert rep_opt.rms == pytest.approx(math.sqrt(1 / 2), rel=0.05)


def test_reprojection_error_of_exact_points_is_zero(rng: np.random.Generator) -> None:
    rig = build_thesis_rig()
    X = _scene(rng, 10)
    ul, ur = rig.project(X)
    rep = rig.reprojection_error(X, ul, ur + np.array([3.0, 4.0]))
    assert np.allclose(rep.left, 0, atol=1e-9) and np.allclose(rep.right, 5.0)
    assert rep.rms == pytest.approx(math.sqrt(25 / 2))


def test_transforms_are_inverse_and_agree_with_projection_matrices(
    rng: np.random.Generator,
) -> None:
    rig = build_thesis_rig()
    assert np.allclose(rig.left_to_right @ rig.right_to_left, np.eye(4), atol=1e-15)
    X = _scene(rng, 20)
    Xh = np.c_[X, np.ones(20)]
    assert np.allclose((Xh @ rig.left_to_right.T)[:, :3], rig.to_right(X))
    assert np.allclose((rig.right_to_left @ np.r_[0, 0, 0, 1.0])[:3], rig.right_center)
    p = Xh @ rig.projection_right.T
    ideal = rig.right.undistort_points(rig.project(X)[1])
    assert np.allclose(p[:, :2] / p[:, 2:], ideal, atol=1e-8)


@pytest.mark.parametrize("name", sorted(RIGS))
def test_rectification_aligns_rows(name: str, rng: np.random.Generator) -> None:
    import cv2

    rig = RIGS[name]()
    rect = rig.rectify()
    X = _scene(rng, 200)
    ul, ur = rig.project(X)
    rl = cv2.undistortPoints(
        ul.reshape(-1, 1, 2),
        rig.left.K,
        rig.left.dist,
        R=rect.R1,
        P=rect.P1,
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-12),
    ).reshape(-1, 2)
    rr = cv2.undistortPoints(
        ur.reshape(-1, 1, 2),
        rig.right.K,
        rig.right.dist,
        R=rect.R2,
        P=rect.P2,
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-12),
    ).reshape(-1, 2)
    assert np.abs(rl[:, 1] - rr[:, 1]).max() < 1e-3
    # the rectified rig triangulates the rectified pixels to the rotated points
    got = rect.rig.triangulate(rl, rr, method="linear")
    assert np.abs(got - X @ rect.R1.T).max() < 1e-4
    assert rect.rig.baseline == pytest.approx(rig.baseline)
    assert rect.map_left[0].shape == (rig.left.height, rig.left.width)
    img = np.zeros((rig.left.height, rig.left.width, 3), np.uint8)
    a, b = rect.remap(img, img)
    assert a.shape == img.shape and b.shape == img.shape


def test_rectify_rejects_bad_alpha() -> None:
    with pytest.raises(CalibrationError, match="alpha must be in"):
        build_default_rig().rectify(alpha=2.0)


@pytest.mark.parametrize(
    ("R", "T", "match"),
    [
        (np.eye(3) * 1.01, [-0.12, 0, 0], "not a rotation matrix"),
        (np.diag([1.0, 1.0, -1.0]), [-0.12, 0, 0], r"det = -1"),
        (np.eye(2), [-0.12, 0, 0], r"R has shape \(2, 2\)"),
        (np.full((3, 3), np.nan), [-0.12, 0, 0], "R is not finite"),
        (np.eye(3), [0.0, 0.0, 0.0], "zero baseline"),
        (np.eye(3), [np.nan, 0.0, 0.0], "T is not finite"),
        (np.eye(3), [1.0, 2.0], r"T has shape \(2,\)"),
    ],
)
def test_bad_extrinsics_raise(R: np.ndarray, T: list[float], match: str) -> None:
    cam = CameraIntrinsics.from_fovy(60.0, 640, 480)
    with pytest.raises(CalibrationError, match=match):
        StereoRig(cam, cam, R, np.asarray(T))


def test_rig_records_round_trip_bit_exactly() -> None:
    rig = build_thesis_rig()
    back = StereoRig.from_record(rig.to_record())
    assert back.allclose(rig, atol_px=0.0, atol_m=0.0)
    assert np.array_equal(back.fundamental, rig.fundamental)
    s = rig.summary()
    assert s["baseline_m"] == pytest.approx(0.16, abs=1e-4)
    assert "StereoRig" in repr(rig)
