"""``handbridge render --hands``: the two-hand file layout, one hand of a two-hand motion,
``--hands 1`` exactly as before, bad input refused before any work."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from handbridge.cli import main
from handbridge.render.truth import HANDS_NPZ_KEYS, groundtruth_hand, load_groundtruth


def _render(out: Path, *args: str) -> int:
    return main(["render", *args, "--no-progress", "--out", str(out)])


def test_two_hands_write_the_hand_axis_and_one_hand_alone_matches(tmp_path: Path) -> None:
    common = ["--sequence", "crossing", "--frames", "3", "--fps", "2", "--seed", "5"]
    both, alone = tmp_path / "both", tmp_path / "alone"
    assert _render(both, "--hands", "2", "--hand-length", "0.17", "0.19", *common) == 0
    gt = load_groundtruth(both / "groundtruth.npz")
    assert set(gt) == set(HANDS_NPZ_KEYS)
    assert list(gt["hand_sides"]) == ["left", "right"]
    assert gt["keypoints_left"].shape == (3, 2, 21, 3)
    assert gt["tips_left"].shape == (3, 2, 5, 3) and gt["visible_left"].shape == (3, 2, 21)
    assert gt["mask_left"].shape == (3, 2, 480, 640)
    assert not np.any(gt["mask_left"][:, 0] & gt["mask_left"][:, 1])
    assert not np.any(gt["hidden_by_other_left"] & gt["visible_left"])
    meta = json.loads((both / "meta.json").read_text())
    assert meta["config"]["hand_lengths"] == [0.17, 0.19] and meta["config"]["hands"] == 2
    assert [h["side"] for h in meta["hands"]] == ["left", "right"]
    assert set(meta["npz_keys"]) == set(HANDS_NPZ_KEYS)
    assert len(list((both / "left").iterdir())) == 3

    args = ["--hands", "2", "--only-hand", "right", "--hand-length", "0.17", "0.19", *common]
    assert _render(alone, *args) == 0
    one = load_groundtruth(alone / "groundtruth.npz")
    assert "hand_sides" not in one and one["keypoints_left"].shape == (3, 21, 3)
    right = groundtruth_hand(gt, 1)
    for key in ("keypoints_left", "uv_right", "joint_angles", "wrist_pose", "timestamps_left"):
        np.testing.assert_array_equal(one[key], right[key], err_msg=key)
    # Alone, the right hand is never hidden by the left one: it is seen at least as much.
    assert one["visible_left"].sum() >= right["visible_left"].sum()


def test_hands_1_is_the_default_byte_for_byte(tmp_path: Path) -> None:
    common = ["--sequence", "pinch_grasp", "--object", "--frames", "2", "--seed", "2",
              "--hand-length", "0.16", "--noise", "2"]  # fmt: skip
    a, b = tmp_path / "a", tmp_path / "b"
    assert _render(a, *common) == 0
    assert _render(b, "--hands", "1", *common) == 0
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    gt = load_groundtruth(a / "groundtruth.npz")
    assert "hand_sides" not in gt and gt["keypoints_left"].shape == (2, 21, 3)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--hands", "3", "--sequence", "crossing"], r"--hands must be one of 1, 2; got 3"),
        (["--hands", "0", "--sequence", "waving"], r"--hands must be one of 1, 2; got 0"),
        (["--hands", "2", "--sequence", "waving"], r"'waving' \(a one-hand sequence.*'handover'"),
        (["--sequence", "handover"], r"'handover' is a two-hand sequence: pass --hands 2"),
        (["--hands", "2", "--sequence", "crossing", "--side", "left"], r"--side left is for one"),
        (["--hands", "2", "--sequence", "handover", "--object"], r"bring their own objects"),
        (["--hands", "2", "--sequence", "crossing", "--only-hand", "both"],
         r"--only-hand must be one of left, right; got 'both'"),
        (["--sequence", "waving", "--only-hand", "left"], r"--only-hand .*pass --hands 2"),
        (["--sequence", "waving", "--hand-sides", "left", "right"], r"--hand-sides is for two"),
        (["--hands", "2", "--sequence", "crossing", "--hand-sides", "right", "thumb"],
         r"--hand-sides takes sides, each one of left, right; got 'thumb'"),
        (["--sequence", "waving", "--hand-length", "0.17", "0.19"], r"one length with --hands 1"),
        (["--hands", "2", "--sequence", "crossing", "--hand-length", "0.17", "0.18", "0.19"],
         r"1 \(both hands\) or 2 lengths"),
        (["--hands", "2", "--sequence", "crossing", "--hand-length", "0.17", "0.5"],
         r"right hand length must be in \[0.12, 0.25\] m; got 0.5"),
    ],
)  # fmt: skip
def test_bad_hands_input_is_an_error_and_writes_nothing(
    tmp_path: Path, capsys, args: list[str], message: str
) -> None:
    out = tmp_path / "out"
    assert _render(out, *args, "--frames", "2") == 1
    assert re.search(message, capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []
