"""``handbridge track --hands 2`` on rendered two-hand image folders: the hand axis, the
accuracy against the renderer's truth, a second hand that never appears, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from handbridge.cli import main
from handbridge.stereo import default_rig


def _write(
    root: Path, frames: int, only_hand: str | None = None
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Render ``frames`` of the bimanual "wave_and_pinch" sequence (seed 3: the left
    hand pinches the ball, its tips hidden) to image folders; per frame the true tips
    (2, 5, 3) and wrists (2, 3) (both hands; with ``only_hand``, that hand's)."""
    from handbridge.render import BimanualConfig, BimanualSource

    (root / "left").mkdir(parents=True)
    (root / "right").mkdir()
    tips, wrists = [], []
    cfg = BimanualConfig(sequence="wave_and_pinch", frames=frames, seed=3, only_hand=only_hand)  # type: ignore[arg-type]
    with BimanualSource(cfg) as src:
        for i, fr in enumerate(src):
            assert fr.left is not None and fr.right is not None
            cv2.imwrite(str(root / "left" / f"{i:06d}.png"), fr.left)
            cv2.imwrite(str(root / "right" / f"{i:06d}.png"), fr.right)
            truth = fr.truth
            tips.append(np.asarray(truth.tips_left))  # type: ignore[union-attr]
            hands = truth.hands if only_hand is None else (truth,)  # type: ignore[union-attr]
            wrists.append(np.array([g.wrist_pose_left[:3, 3] for g in hands]))
    default_rig().save(root / "rig.yaml")
    return tips, wrists


def _track(root: Path, *extra: str) -> list[str]:
    return [
        "track",
        "--left",
        str(root / "left"),
        "--right",
        str(root / "right"),
        "--calib",
        str(root / "rig.yaml"),
        "--out",
        str(root / "poses.npz"),
        "--hand-length",
        "0.18",
        "--json",
        *extra,
    ]


def test_two_hands_gain_a_hand_axis_and_match_the_truth(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tips, wrists = _write(tmp_path, 8)
    truth, wrist = np.array(tips), np.array(wrists)  # (T, 2, 5, 3), (T, 2, 3)
    assert main(_track(tmp_path, "--hands", "2")) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["hands"] == 2 and summary["hands_never_found"] == []
    assert summary["frames_side_conflict"] == 0
    with np.load(tmp_path / "poses.npz", allow_pickle=False) as z:
        assert z["hand_sides"].tolist() == ["left", "right"]
        assert z["tips_left"].shape == (8, 2, 5, 3) and z["tips_seen"].shape == (8, 2, 5)
        assert z["wrist_pose_left"].shape == (8, 2, 4, 4)
        assert z["joint_angles"].shape == (8, 2, 20) and z["keypoints_left"].shape == (8, 2, 21, 3)
        assert z["track_id"].shape == (8, 2) and z["tips_source"].shape == (8, 2, 5)
        assert z["timestamps"].shape == (8,) and z["time_perception"].shape == (8,)
        has = z["has_hand"]
        # both hands reported once their tracks started and their sides were tested
        # (the side test decides a clear case after 2 frames; until then not reported)
        assert has[3:].all() and not has[:2].any()
        # each hand one track, the two different
        ids = z["track_id"][has.all(axis=1)]
        assert len(set(ids[:, 0])) == 1 and len(set(ids[:, 1])) == 1 and ids[0, 0] != ids[0, 1]
        # each hand on its own wrist (not the other's, 27 cm away)
        w_err = np.linalg.norm(z["wrist_pose_left"][:, :, :3, 3] - wrist, axis=2)
        assert np.median(w_err[has]) < 0.01
        seen = z["tips_seen"] & has[..., None]
        assert (
            seen[:, 1].sum() >= 25
        )  # the right hand's tips from frame 3 (the left's hold the ball)
        err = np.linalg.norm(z["tips_left"] - truth, axis=3)
        assert np.median(err[seen]) < 5e-3


def test_a_second_hand_that_never_appears_is_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _write(tmp_path, 6, only_hand="right")  # the left hand is not in the scene
    assert main(_track(tmp_path, "--hands", "2")) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["hands_never_found"] == ["left"]
    assert summary["frames_with_hand"]["left"] == 0
    with np.load(tmp_path / "poses.npz", allow_pickle=False) as z:
        # the right hand reported once its side was tested (2 frames after its start)
        assert not z["has_hand"][:, 0].any() and z["has_hand"][3:, 1].all()


def test_bad_hands_options_are_clear_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    default_rig().save(tmp_path / "rig.yaml")
    assert main(_track(tmp_path, "--hands", "3")) == 1
    assert "--hands 3 not supported; valid: 1, 2" in capsys.readouterr().err
    assert main(_track(tmp_path, "--hands", "2", "--side", "left")) == 1
    err = capsys.readouterr().err
    assert "--side left names the one hand of --hands 1" in err and "valid:" in err
    assert not (tmp_path / "poses.npz").exists()
