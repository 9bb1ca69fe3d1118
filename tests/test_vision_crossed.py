"""Of two crossed fingers the one in front, forming the outline, is still reported
(``TipEvidenceConfig.cross_outline``, `crossed.crossed_winners`)."""

from __future__ import annotations

import numpy as np
import pytest
from test_vision_support import hand_pose_facing

from handbridge.errors import ConfigError
from handbridge.hand import HandModel, HandPose
from handbridge.vision.model_fit import TipEvidenceConfig


def _crossed_ring_and_little() -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (21, 3) [m] and wrist pose of a right hand whose ring and little tips
    lie across each other (abducted toward each other as far as they go)."""
    model = HandModel.default(side="right")
    w = hand_pose_facing(model, 0.5)
    q = np.zeros(20)
    lim = model.limits
    q[12], q[16] = lim[12, 0], lim[16, 1]
    return model.forward(HandPose(side="right", wrist_pose=w, angles=q)), w


def test_the_crossed_finger_forming_the_outline_is_kept() -> None:
    from handbridge.vision.crossed import crossed_fingers, crossed_pairs, crossed_winners

    kp, w = _crossed_ring_and_little()
    assert crossed_pairs(kp, w, 0.005) == [(3, 4)]
    assert crossed_fingers(kp, w, 0.005).tolist() == [False, False, False, True, True]
    shown = np.ones(5, bool)
    # ring on the outline in both views (18 points in the fewer), little hardly (2)
    counts = np.array([0, 0, 0, 18, 2])
    assert crossed_winners(kp, w, 0.005, counts, shown).tolist() == [0, 0, 0, 1, 0]
    # the other way round: the little finger
    counts = np.array([0, 0, 0, 2, 18])
    assert crossed_winners(kp, w, 0.005, counts, shown).tolist() == [0, 0, 0, 0, 1]
    # neither forms over twice the other's outline: both stay withheld
    counts = np.array([0, 0, 0, 10, 6])
    assert not crossed_winners(kp, w, 0.005, counts, shown).any()
    # the images do not show the ring's tip (no outline in a view, or the depth
    # contradicts it): withheld however many points the other view gives
    counts = np.array([0, 0, 0, 18, 2])
    shown[3] = False
    assert not crossed_winners(kp, w, 0.005, counts, shown).any()


def test_uncrossed_fingers_have_no_winners() -> None:
    from handbridge.vision.crossed import crossed_winners

    model = HandModel.default(side="right")
    w = hand_pose_facing(model, 0.5)
    kp = model.forward(HandPose(side="right", wrist_pose=w, angles=np.zeros(20)))
    counts = np.array([5, 18, 2, 18, 2])
    assert not crossed_winners(kp, w, 0.005, counts, np.ones(5, bool)).any()


def test_cross_outline_must_be_a_bool() -> None:
    with pytest.raises(ConfigError, match="cross_outline"):
        TipEvidenceConfig(cross_outline=1)  # type: ignore[arg-type]
