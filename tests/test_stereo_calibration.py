"""Chessboard stereo calibration: synthetic rigs are recovered, real pairs match OpenCV."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_path

from handbridge.errors import CalibrationError
from handbridge.stereo import (
    CameraIntrinsics,
    Chessboard,
    StereoRig,
    build_thesis_rig,
    calibrate_from_corners,
    calibrate_stereo,
    find_chessboard,
    pair_files,
    rotation_angle_deg,
)
from handbridge.stereo.chessboard_render import ChessboardRenderer

BOARD = Chessboard(9, 6, 0.025)


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    ax, ay, az = np.radians([rx, ry, rz])
    Rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    Ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    Rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def board_poses(rig: StereoRig, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Random board_to_left poses with every corner well inside both images."""
    obj = BOARD.object_points()
    centre = obj.mean(axis=0)
    poses: list[np.ndarray] = []
    while len(poses) < n:
        M = np.eye(4)
        M[:3, :3] = _rot(*rng.uniform([-35, -35, -20], [35, 35, 20]))
        z = rng.uniform(0.4, 0.75)
        target = np.array([rng.uniform(-0.12, 0.12) * z + 0.5 * rig.right_center[0], 0, z])
        target[1] = rng.uniform(-0.08, 0.08) * z
        M[:3, 3] = target - M[:3, :3] @ centre
        X = obj @ M[:3, :3].T + M[:3, 3]
        ul, ur = rig.project(X)
        if rig.left.in_image(ul, 25).all() and rig.right.in_image(ur, 25).all():
            poses.append(M)
    return poses


def assert_recovers(rig: StereoRig, truth: StereoRig, baseline_rel: float, rot_deg: float) -> None:
    assert abs(rig.baseline - truth.baseline) / truth.baseline < baseline_rel
    assert rotation_angle_deg(rig.R @ truth.R.T) < rot_deg
    direction = np.dot(rig.T, truth.T) / (rig.baseline * truth.baseline)
    assert math.degrees(math.acos(min(1.0, direction))) < 1.0


def test_recovers_a_known_rig_from_projected_corners(rng: np.random.Generator) -> None:
    truth = build_thesis_rig()
    poses = board_poses(truth, 15, rng)
    obj = BOARD.object_points()
    cl, cr = [], []
    for M in poses:
        ul, ur = truth.project(obj @ M[:3, :3].T + M[:3, 3])
        cl.append(ul + rng.normal(0, 0.1, ul.shape))
        cr.append(ur + rng.normal(0, 0.1, ur.shape))
    res = calibrate_from_corners(BOARD, cl, cr, truth.left.size)
    assert len(res.used) == 15 and not res.rejected
    assert 0.05 < res.rms_stereo < 0.2  # the 0.1 px noise, seen through the model
    assert_recovers(res.rig, truth, 0.01, 0.2)
    assert abs(res.rig.left.fx - truth.left.fx) / truth.left.fx < 0.01


def test_recovers_a_known_rig_from_rendered_images(rng: np.random.Generator) -> None:
    # rendered images with lens distortion: detection, sub-pixel refinement, calibration
    truth = build_thesis_rig()
    poses = board_poses(truth, 12, rng)
    rl = ChessboardRenderer(truth.left, BOARD)
    rr = ChessboardRenderer(truth.right, BOARD)
    pairs = [(rl.render(M), rr.render(truth.left_to_right @ M)) for M in poses]
    res = calibrate_stereo(pairs, BOARD)
    assert len(res.used) == 12, res.rejected
    assert res.rms_stereo < 0.15
    assert_recovers(res.rig, truth, 0.01, 0.2)
    assert abs(res.rig.left.fx - truth.left.fx) / truth.left.fx < 0.01
    # true correspondences anywhere in the view satisfy the calibrated epipolar geometry
    X = rng.uniform([-0.2, -0.15, 0.5], [0.2, 0.15, 1.2], (500, 3))
    assert np.percentile(res.rig.epipolar_distance(*truth.project(X)), 95) < 0.3


def test_reversed_corner_order_in_one_image_is_repaired(rng: np.random.Generator) -> None:
    truth = build_thesis_rig()
    poses = board_poses(truth, 8, rng)
    obj = BOARD.object_points()
    cl, cr = [], []
    for M in poses:
        ul, ur = truth.project(obj @ M[:3, :3].T + M[:3, 3])
        cl.append(ul)
        cr.append(ur)
    cr[3] = cr[3][::-1].copy()  # the detector started from the far end of the board
    res = calibrate_from_corners(BOARD, cl, cr, truth.left.size)
    assert len(res.used) == 8
    assert_recovers(res.rig, truth, 1e-4, 1e-3)


def test_missing_boards_are_reported_and_too_few_pairs_raise(rng: np.random.Generator) -> None:
    truth = build_thesis_rig()
    poses = board_poses(truth, 5, rng)
    obj = BOARD.object_points()
    cl: list[np.ndarray | None] = []
    cr: list[np.ndarray | None] = []
    for M in poses:
        ul, ur = truth.project(obj @ M[:3, :3].T + M[:3, 3])
        cl.append(ul)
        cr.append(ur)
    cr[0] = None
    cl[1] = None
    names = [f"v{i}" for i in range(5)]
    res = calibrate_from_corners(BOARD, cl, cr, truth.left.size, names=names)
    assert res.used == ("v2", "v3", "v4")
    assert dict(res.rejected) == {
        "v0": "board not found in the right image",
        "v1": "board not found in the left image",
    }
    assert res.views_left == 4 and res.views_right == 4
    cr[2] = None
    with pytest.raises(CalibrationError, match="only 2 pairs show the board in both images"):
        calibrate_from_corners(BOARD, cl, cr, truth.left.size, names=names)
    with pytest.raises(CalibrationError, match=r"have shape \(10, 2\); want \(54, 2\)"):
        calibrate_from_corners(BOARD, [np.zeros((10, 2))] * 3, cr[:3], truth.left.size)


def test_no_board_means_none() -> None:
    assert find_chessboard(np.full((120, 160), 200, np.uint8), BOARD) is None


def test_chessboard_spec() -> None:
    b = Chessboard.parse("9x6", 0.03)
    assert (b.cols, b.rows, b.square, b.n_corners) == (9, 6, 0.03, 54)
    assert np.allclose(b.object_points()[1], [0.03, 0, 0])
    assert np.allclose(b.object_points()[9], [0, 0.03, 0])
    with pytest.raises(CalibrationError, match="must be COLSxROWS"):
        Chessboard.parse("nine by six")
    with pytest.raises(CalibrationError, match="square size must be > 0"):
        Chessboard(9, 6, 0.0)
    with pytest.raises(CalibrationError, match=">= 2 inner corners"):
        Chessboard(1, 6)


def test_pair_files(tmp_path: Path) -> None:
    for name in ("left1.png", "right1.png", "left2.png", "right2.png", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    pairs = pair_files(tmp_path)
    assert [(a.name, b.name) for a, b in pairs] == [
        ("left1.png", "right1.png"),
        ("left2.png", "right2.png"),
    ]
    assert len(pair_files(None, str(tmp_path / "left*.png"), str(tmp_path / "right*.png"))) == 2
    (tmp_path / "right3.png").write_bytes(b"")
    with pytest.raises(CalibrationError, match=r"without a partner: right3.png"):
        pair_files(tmp_path)
    with pytest.raises(CalibrationError, match=r"matches 2 files.*matches 3"):
        pair_files(None, str(tmp_path / "left*.png"), str(tmp_path / "right*.png"))
    with pytest.raises(CalibrationError, match="pairs folder not found"):
        pair_files(tmp_path / "nope")
    with pytest.raises(CalibrationError, match="cannot read image"):
        calibrate_stereo([(tmp_path / "left1.png", tmp_path / "right1.png")], BOARD)


# ---------------------------------------------------------------- real pairs
@pytest.fixture(scope="module")
def real_pairs() -> list[tuple[Path, Path]]:
    return pair_files(shared_path("data", "stereo_chessboard"))


@pytest.fixture(scope="module")
def ours(real_pairs: list[tuple[Path, Path]]):  # type: ignore[no-untyped-def]
    return calibrate_stereo(real_pairs, BOARD)


@pytest.fixture(scope="module")
def opencv_reference(real_pairs: list[tuple[Path, Path]]) -> dict[str, object]:
    """OpenCV's own pipeline, written out as its samples do (independent of ours)."""
    import cv2

    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.025
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    objs, L, R = [], [], []
    found = 0
    for lp, rp in real_pairs:
        gl = cv2.imread(str(lp), cv2.IMREAD_GRAYSCALE)
        gr = cv2.imread(str(rp), cv2.IMREAD_GRAYSCALE)
        okl, cl = cv2.findChessboardCorners(gl, (9, 6))
        okr, cr = cv2.findChessboardCorners(gr, (9, 6))
        if okl and okr:
            found += 1
            objs.append(obj)
            L.append(cv2.cornerSubPix(gl, cl, (11, 11), (-1, -1), crit))
            R.append(cv2.cornerSubPix(gr, cr, (11, 11), (-1, -1), crit))
    size = gl.shape[::-1]
    _, K1, D1, _, _ = cv2.calibrateCamera(objs, L, size, None, None)
    _, K2, D2, _, _ = cv2.calibrateCamera(objs, R, size, None, None)
    rms, *_, Rm, T, _, _ = cv2.stereoCalibrate(
        objs, L, R, K1, D1, K2, D2, size, flags=cv2.CALIB_FIX_INTRINSIC
    )
    return {"found": found, "rms": rms, "R": Rm, "T": T.reshape(3)}


def test_real_pairs_find_every_board(ours, real_pairs) -> None:  # type: ignore[no-untyped-def]
    assert len(real_pairs) == 25
    assert len(ours.used) == 25 and ours.rejected == ()
    assert ours.rig.left.size == (640, 512)


def test_real_pairs_match_opencv(ours, opencv_reference) -> None:  # type: ignore[no-untyped-def]
    ref = opencv_reference
    assert ref["found"] == 25
    assert ours.rms_stereo <= 0.3
    assert ours.rms_left <= 0.3 and ours.rms_right <= 0.3
    ref_baseline = float(np.linalg.norm(ref["T"]))
    assert abs(ours.rig.baseline - ref_baseline) / ref_baseline < 0.02
    assert rotation_angle_deg(ours.rig.R @ np.asarray(ref["R"]).T) < 0.3
    # the data's own description: ~9.6 cm baseline, ~4 deg rotation with 25 mm squares
    assert 0.09 < ours.rig.baseline < 0.10
    assert 3.5 < rotation_angle_deg(ours.rig.R) < 4.5


def test_real_rig_round_trips_and_is_epipolar_consistent(ours, real_pairs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = ours.rig.save(tmp_path / "real.yaml")
    rig = StereoRig.load(path)
    assert rig.allclose(ours.rig)
    # corners of a real pair lie on each other's epipolar lines (to ~ the RMS)
    cl = find_chessboard(real_pairs[0][0], BOARD)
    cr = find_chessboard(real_pairs[0][1], BOARD)
    assert cl is not None and cr is not None
    assert np.median(rig.epipolar_distance(cl, cr)) < 0.5
    assert isinstance(rig.left, CameraIntrinsics) and rig.left.has_distortion
