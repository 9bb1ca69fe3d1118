"""Labels from keypoints: skin / non-skin pixels, the hand's extent, open hands, tip
pairing, and the real-frame skin tools (`skin_real`) on a small written video."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_hand_region import open_hand

from handbridge.errors import ConfigError, SourceError
from handbridge.vision.detector import Detection, detection_from_keypoints
from handbridge.vision.hand_labels import (
    LabelConfig,
    SkinLabels,
    is_open_hand,
    label_precision_recall,
    match_tips,
    on_hand,
    skin_labels,
)
from handbridge.vision.skin import SkinModel
from handbridge.vision.skin_real import (
    RealCounts,
    blend,
    count_video,
    label_frames,
    read_frames,
    score_frames,
    split_frames,
    video_frame_count,
)


def test_skin_labels_mark_the_hand_and_leave_the_forearm_unlabelled() -> None:
    kp = open_hand((320.0, 300.0))
    lab = skin_labels(kp, (480, 640))
    assert lab.skin[int(kp[9, 1]), int(kp[9, 0])]  # a knuckle: skin
    assert lab.skin[int(kp[7, 1]), int(kp[7, 0])]  # along a finger: skin
    assert not (lab.skin & lab.nonskin).any()
    assert lab.nonskin[20, 20] and lab.nonskin[300, 620]  # far away: not skin
    forearm = (int(kp[0, 0]), int(kp[0, 1]) + 150)
    assert not lab.nonskin[forearm[1], forearm[0]] and not lab.skin[forearm[1], forearm[0]]
    between = ((kp[8] + kp[12]) / 2).astype(int)  # between two fingers: unlabelled
    assert not lab.skin[between[1], between[0]] and not lab.nonskin[between[1], between[0]]
    extent = on_hand(kp)
    assert extent.contains(kp).all() and not np.any(extent.normal)  # uncut


def test_label_precision_recall_ignores_unlabelled_pixels() -> None:
    skin = np.zeros((10, 10), bool)
    skin[:, :3] = True
    non = np.zeros((10, 10), bool)
    non[:, 6:] = True
    pred = np.zeros((10, 10), bool)
    pred[:, :6] = True  # all skin, plus unlabelled columns 3-5
    assert label_precision_recall(pred, SkinLabels(skin, non)) == (1.0, 1.0)
    pred[:, 6:8] = True  # two non-skin columns
    p, r = label_precision_recall(pred, SkinLabels(skin, non))
    assert p == pytest.approx(30 / 50) and r == 1.0


def test_open_hand_needs_straight_fingers_apart() -> None:
    kp = open_hand()
    assert is_open_hand(kp)
    fist = kp.copy()
    fist[8] = fist[6]  # the index tip folded back onto its PIP
    assert not is_open_hand(fist)
    closed = kp.copy()
    closed[[13, 14, 15, 16], 0] = kp[[9, 10, 11, 12], 0] + 2.0  # ring on the middle finger
    assert not is_open_hand(closed)
    with pytest.raises(ConfigError, match="straight must be in"):
        LabelConfig(straight=0.0)
    with pytest.raises(ConfigError, match="must exceed truth_margin"):
        LabelConfig(nonskin_margin=1.0, truth_margin=1.0)


def test_tips_pair_one_to_one_within_the_gate() -> None:
    kp = open_hand()
    tips = kp[[4, 8, 12, 16, 20]]
    cand = np.vstack([tips[[2, 0, 1]] + 3.0, [[0.0, 0.0]]])  # three near, one far
    m = match_tips(kp, cand, gate=10.0)
    np.testing.assert_allclose(m.distance[:3], np.hypot(3.0, 3.0))
    assert np.isnan(m.distance[3:]).all() and m.candidate.tolist() == [1, 2, 0, -1, -1]
    assert np.isnan(match_tips(kp, np.zeros((0, 2)), 10.0).distance).all()


def _video(path: Path, n: int, kp: np.ndarray) -> None:
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240))
    assert out.isOpened()
    for i in range(n):
        img = np.full((240, 320, 3), (200, 120, 60), np.uint8)  # a blue wall
        lab = skin_labels(kp, (240, 320))
        img[lab.skin] = (120, 150, 215)  # skin where the hand is
        img[0, 0] = i  # frames differ
        out.write(img)
    out.release()


class _Fixed:
    """A detector finding the same keypoints in every image."""

    name = "fixed"

    def __init__(self, kp: np.ndarray) -> None:
        self.kp = kp

    def detect(self, image: np.ndarray, hint: Detection | None = None) -> list[Detection]:
        return [detection_from_keypoints(self.kp, "right")]

    def close(self) -> None:
        pass


def test_video_frames_split_count_blend_and_score(tmp_path: Path) -> None:
    kp = open_hand((160.0, 170.0), scale=0.6)
    path = tmp_path / "hand.avi"
    _video(path, 6, kp)
    assert video_frame_count(path) == 6
    assert [i for i, _ in read_frames(path, [1, 4])] == [1, 4]
    train, held = split_frames(6, "even")
    assert train.tolist() == [0, 2, 4] and held.tolist() == [1, 3, 5]
    assert split_frames(6, "second")[0].tolist() == [3, 4, 5]
    assert len(split_frames(6, "all")[1]) == 0
    with pytest.raises(ConfigError, match="unknown frame split 'half'; valid: 'all', 'even'"):
        split_frames(6, "half")
    counts = count_video(path, _Fixed(kp), train)
    assert counts.frames == 3 and counts.missed == 0 and counts.skin_hist.sum() > 0
    rendered = SkinModel.default()
    np.testing.assert_allclose(blend(rendered, counts, 0.0).lut, rendered.lut, atol=0.5)
    real = blend(rendered, counts, 1.0)
    frames = list(label_frames(path, _Fixed(kp), held))
    (score,) = score_frames([real], frames)
    assert score.frames == 3 and score.precision > 0.95 and score.recall > 0.95
    with pytest.raises(ConfigError, match=r"weight must be in \[0, 1\], got 1.5"):
        blend(rendered, counts, 1.5)
    empty = RealCounts(np.zeros((64, 64)), counts.nonskin_hist, 0, 3)
    with pytest.raises(ConfigError, match="no skin or no non-skin"):
        blend(rendered, empty, 0.5)
    with pytest.raises(SourceError, match="does not exist"):
        next(read_frames(tmp_path / "missing.mp4", None))


def test_skin_train_video_options_are_checked_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from handbridge.cli import main

    out = str(tmp_path / "s.npz")
    video = tmp_path / "v.avi"
    _video(video, 2, open_hand((160.0, 170.0), scale=0.6))
    cases = (
        (["--video", str(tmp_path / "none.mp4")], "does not exist"),
        (["--video", str(video), "--video-split", "half"], "--video-split 'half' unknown"),
        (["--video", str(video), "--video-weight", "2"], r"--video-weight must be in \[0, 1\]"),
    )
    for extra, message in cases:
        assert main(["skin", "train", "--out", out, *extra]) == 1
        assert re.search(message, capsys.readouterr().err), message
    assert not Path(out).exists()
