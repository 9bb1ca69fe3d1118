"""The vision CLI: skin train from a folder, track image folders, eval on renders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from test_vision_fingertips import spread_angles
from test_vision_support import SKIN_TONES_BGR, hand_pose_facing, render_pair

from handbridge.cli import main
from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES, HandModel
from handbridge.stereo import default_rig


def _write_sequence(root: Path, rng: np.random.Generator, n: int) -> np.ndarray:
    rig = default_rig()
    model = HandModel.default()
    (root / "left").mkdir(parents=True)
    (root / "right").mkdir()
    (root / "masks").mkdir()
    tips = []
    for i in range(n):
        pose = hand_pose_facing(model, offset=(0.003 * i, 0.0))
        fr, kp, (ml, _) = render_pair(
            rig, model, pose, spread_angles(model), rng, colour=SKIN_TONES_BGR[i % 4]
        )
        cv2.imwrite(str(root / "left" / f"{i:06d}.png"), fr.left)
        cv2.imwrite(str(root / "right" / f"{i:06d}.png"), fr.right)
        cv2.imwrite(str(root / "masks" / f"{i:06d}.png"), ml.astype(np.uint8) * 255)
        tips.append(kp[list(TIP_INDICES)])
    return np.array(tips)


def test_skin_train_then_track_folders(tmp_path: Path, rng: np.random.Generator) -> None:
    tips = _write_sequence(tmp_path, rng, 4)
    skin = tmp_path / "skin.npz"
    assert (
        main(
            [
                "skin",
                "train",
                "--images",
                str(tmp_path / "left"),
                "--masks",
                str(tmp_path / "masks"),
                "--out",
                str(skin),
                "--json",
            ]
        )
        == 0
    )
    rig = tmp_path / "rig.yaml"
    default_rig().save(rig)
    out = tmp_path / "poses.npz"
    code = main(
        [
            "track",
            "--left",
            str(tmp_path / "left"),
            "--right",
            str(tmp_path / "right"),
            "--calib",
            str(rig),
            "--skin",
            str(skin),
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    with np.load(out, allow_pickle=False) as z:
        assert z["tips_left"].shape == (4, 5, 3) and z["keypoints_left"].shape == (4, 21, 3)
        assert z["wrist_pose_left"].shape == (4, 4, 4) and z["joint_angles"].shape == (4, 20)
        assert z["has_hand"].all()
        err = np.linalg.norm(z["tips_left"] - tips, axis=2)[z["tips_seen"]]
        assert np.median(err) < 5e-3


def test_bad_options_are_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["skin", "train", "--images", str(tmp_path), "--out", str(tmp_path / "s.npz")]) == 1
    assert "--images and --masks go together" in capsys.readouterr().err
    assert main(["eval", "--sequences", "flying"]) == 1
    assert "unknown sequence 'flying'; valid: 'all'" in capsys.readouterr().err
    from handbridge.commands.vision import _parse_sequences

    with pytest.raises(ConfigError, match="power_grasp\\+object"):
        _parse_sequences("power_grasp+cup")
    assert ("power_grasp", True) in _parse_sequences("power_grasp+object,waving")


def test_eval_one_rendered_sequence_scores_against_truth() -> None:
    from handbridge.evaluation import evaluate_sequence, format_table

    row = evaluate_sequence("waving", False, "dtw", default_rig(), seed=0, frames=4)
    assert row["frames"] == 4 and row["frames_lost"] == 0
    assert row["tip_median_mm"] is not None and row["tip_median_mm"] < 5.0
    assert row["palm_deg_median"] is not None and row["palm_deg_median"] < 15.0
    # predicted (not seen) tips are scored apart; a waving hand shows all of them
    assert row["tips_predicted"] + row["tips_measured"] <= 5 * row["frames"]
    assert (row["pred_median_mm"] is None) == (row["tips_predicted"] == 0)
    assert "waving" in format_table([row]) and "pred50" in format_table([row])
