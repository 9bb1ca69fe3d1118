"""``handbridge calib calibrate`` and ``handbridge calib show``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from handbridge.cli import main
from handbridge.stereo import Chessboard, StereoRig, build_default_rig, rotation_angle_deg
from handbridge.stereo.chessboard_render import ChessboardRenderer
from handbridge.stereo.defaults import DEFAULT_RIG_FILE


def _write_pairs(folder: Path, rng: np.random.Generator, n: int = 8) -> StereoRig:
    """Rendered chessboard pairs of the default rig, left<i>.png / right<i>.png."""
    rig = build_default_rig()
    board = Chessboard(9, 6, 0.025)
    rl, rr = ChessboardRenderer(rig.left, board), ChessboardRenderer(rig.right, board)
    centre = board.object_points().mean(axis=0)
    written = 0
    while written < n:
        rvec = rng.uniform(-0.5, 0.5, 3) * [1, 1, 0.4]
        M = np.eye(4)
        M[:3, :3] = cv2.Rodrigues(rvec)[0]
        M[:3, 3] = [
            0.06 + rng.uniform(-0.05, 0.05),
            rng.uniform(-0.04, 0.04),
            rng.uniform(0.4, 0.6),
        ]
        M[:3, 3] -= M[:3, :3] @ centre
        X = board.object_points() @ M[:3, :3].T + M[:3, 3]
        ul, ur = rig.project(X)
        if not (rig.left.in_image(ul, 20).all() and rig.right.in_image(ur, 20).all()):
            continue
        cv2.imwrite(str(folder / f"left{written:02d}.png"), rl.render(M))
        cv2.imwrite(str(folder / f"right{written:02d}.png"), rr.render(rig.left_to_right @ M))
        written += 1
    return rig


def test_calibrate_writes_a_rig_and_prints_rms(
    tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    truth = _write_pairs(pairs, rng)
    out = tmp_path / "rig.yaml"
    args = ["calib", "calibrate", "--pairs", str(pairs), "--board", "9x6", "--square", "0.025"]
    assert main([*args, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "8 used" in text and "stereo" in text and f"wrote {out}" in text
    rig = StereoRig.load(out)
    assert abs(rig.baseline - truth.baseline) / truth.baseline < 0.01
    assert rotation_angle_deg(rig.R) < 0.2
    # the same through the globs, as JSON
    out2 = tmp_path / "rig2.yaml"
    globs = ["--left-glob", str(pairs / "left*.png"), "--right-glob", str(pairs / "right*.png")]
    assert main(["calib", "calibrate", *globs, "--out", str(out2), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["pairs_used"] == 8 and summary["rms_stereo_px"] < 0.3
    assert summary["out"] == str(out2)


def test_calibrate_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calib", "calibrate", "--pairs", str(tmp_path / "no"), "--out", "x.yaml"]) == 1
    assert "pairs folder not found" in capsys.readouterr().err
    (tmp_path / "left1.png").write_bytes(b"")
    code = main(["calib", "calibrate", "--left-glob", "*.png", "--out", "x.yaml"])
    assert code == 1 and "--left-glob needs --right-glob" in capsys.readouterr().err
    args = ["calib", "calibrate", "--pairs", str(tmp_path), "--board", "9by6", "--out", "x.yaml"]
    assert main(args) == 1
    assert "must be COLSxROWS" in capsys.readouterr().err


def test_show_prints_the_rig(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calib", "show", str(DEFAULT_RIG_FILE)]) == 0
    text = capsys.readouterr().out
    assert "baseline       0.12000 m" in text and "640x480" in text
    assert main(["calib", "show", str(DEFAULT_RIG_FILE), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["baseline_m"] == pytest.approx(0.12)
    assert data["left"]["fx"] == pytest.approx(415.692, abs=1e-3)
    assert data["right_center_m"] == pytest.approx([0.12, 0.0, 0.0])


def test_show_ros_pair_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig = build_default_rig()
    rig.save_ros(tmp_path / "l.yaml", tmp_path / "r.yaml")
    args = ["calib", "show", str(tmp_path / "l.yaml"), "--ros-right", str(tmp_path / "r.yaml")]
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["baseline_m"] == pytest.approx(0.12)
    assert main(["calib", "show", str(tmp_path / "missing.yaml")]) == 1
    assert "rig file not found" in capsys.readouterr().err
