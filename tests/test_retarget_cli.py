"""`handbridge retarget` and `handbridge robots`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.cli import main


def test_retarget_cli_json(
    tmp_path: Path, real_keypoints: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    require_menagerie()
    src = tmp_path / "kp.npy"
    np.save(src, real_keypoints[::25])
    out = tmp_path / "q.npz"
    code = main(
        ["retarget", "--robot", "shadow", "--keypoints", str(src), "--out", str(out), "--json"]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == len(real_keypoints[::25])
    assert summary["limit_violations"] == 0 and summary["penetration_frames"] == 0
    with np.load(out, allow_pickle=False) as data:
        assert data["q"].shape == (summary["frames"], 24)
        assert "rh_FFJ1" in data["joint_names"].tolist()
        assert data["tip_errors"].shape[1] == 5


def test_retarget_cli_table_and_errors(
    tmp_path: Path, real_keypoints: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    require_menagerie()
    src = tmp_path / "kp.npy"
    np.save(src, real_keypoints[:2])  # (all-zero keypoints are refused as no hand)
    assert (
        main(
            [
                "retarget",
                "--robot",
                "robotiq_2f85",
                "--keypoints",
                str(src),
                "--out",
                str(tmp_path / "g.npz"),
            ]
        )
        == 0
    )
    assert "robotiq_2f85 (gripper)" in capsys.readouterr().out
    assert (
        main(
            [
                "retarget",
                "--robot",
                "r2d2",
                "--keypoints",
                str(src),
                "--out",
                str(tmp_path / "x.npz"),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err
    assert "unknown robot 'r2d2'; known robots:" in err
    assert "'allegro'" in err and "'wonik_allegro'" in err and "URDF" in err
    np.save(src, np.zeros((2, 20, 3)))
    assert (
        main(
            [
                "retarget",
                "--robot",
                "allegro",
                "--keypoints",
                str(src),
                "--out",
                str(tmp_path / "x.npz"),
            ]
        )
        == 1
    )
    assert "must have shape (N, 21, 3)" in capsys.readouterr().err


def test_robots_cli(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robots", "--no-load", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    names = {(e["robot"], e["side"]) for e in listing}
    assert {
        ("wonik_allegro", "right"),
        ("shadow_hand", "left"),
        ("leap_hand", "left"),
        ("shadow_dexee", "right"),
        ("tetheria_aero_hand_open", "right"),
        ("robotiq_2f85", "right"),
    } <= names
    by_name = {(e["robot"], e["side"]): e for e in listing}
    assert by_name["wonik_allegro", "right"]["config"] == "allegro_right"
    assert "allegro" in by_name["wonik_allegro", "right"]["aliases"]
    assert by_name["leap_hand", "left"]["config"] == "derived"
