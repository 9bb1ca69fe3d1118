"""``handbridge hand ...`` through the real entry point, handbridge.cli.main."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from handbridge.cli import main
from handbridge.hand import FINGERS, JOINT_NAMES, HandModel, random_rigid_transforms


def test_ik_json_summary_on_real_keypoints(
    tmp_path: Path, real_keypoints: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "kp.npy"
    np.save(src, real_keypoints)
    out = tmp_path / "angles.npz"
    assert main(["hand", "ik", "--keypoints", str(src), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == summary["valid_frames"] == 621
    assert summary["fit"] == "segments" and summary["side"] == "right"
    assert set(summary["residual_mm"]) == set(FINGERS)
    for stats in summary["residual_mm"].values():
        assert 0.0 <= stats["median"] <= stats["p95"] <= stats["max"]
    assert set(summary["range_violations"]) == set(JOINT_NAMES)
    assert summary["angles_outside_limits"] == 0
    with np.load(out, allow_pickle=False) as data:
        assert data["angles"].shape == (621, 20) and data["residuals"].shape == (621, 5)
        assert tuple(data["joint_names"]) == JOINT_NAMES
        assert data["valid"].all() and data["palm_poses"].shape == (621, 4, 4)
        assert np.median(data["residuals"][:, 1]) * 1e3 == pytest.approx(
            summary["residual_mm"]["index"]["median"], abs=1e-3
        )


def test_ik_recovers_synthetic_angles_and_skips_bad_frames(
    tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    model = HandModel.default(side="left", hand_length=0.2, coupling=0.5)
    q = model.random_angles(rng, 40)
    kp = model.forward_batch(random_rigid_transforms(rng, 40), q)
    kp[7, 3] = np.nan  # a frame without a hand
    src = tmp_path / "kp.npy"
    np.save(src, kp)
    out = tmp_path / "a.npz"
    args = ["hand", "ik", "--keypoints", str(src), "--out", str(out), "--side", "left",
            "--coupling", "0.5", "--hand-length", "0.2"]  # fmt: skip
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "39/40 frames, left hand" in text and "angles outside limits: 0" in text
    with np.load(out, allow_pickle=False) as data:
        valid = data["valid"]
        assert valid.sum() == 39 and not valid[7]
        assert np.all(np.isnan(data["angles"][7]))
        assert np.max(np.abs(data["angles"][valid] - q[valid])) < 1e-8


def test_ik_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, 20, 3)))
    assert main(["hand", "ik", "--keypoints", str(bad), "--out", str(tmp_path / "o.npz")]) == 1
    assert "must have shape (N, 21, 3) or (21, 3)" in capsys.readouterr().err
    missing = tmp_path / "missing.npy"
    assert main(["hand", "ik", "--keypoints", str(missing), "--out", str(tmp_path / "o.npz")]) == 1
    assert "keypoints file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["hand", "ik", "--keypoints", str(bad), "--out", "o.npz", "--fit", "bones"])


def test_model_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hand", "model", "--hand-length", "0.2", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["hand_length_m"] == 0.2 and len(info["limits_deg"]) == 20
    assert main(["hand", "model"]) == 0
    assert "thumb_cmc_abd" in capsys.readouterr().out
