"""Two hands holding one bar (`BimanualTracker`, `blob_split.keep_parts`,
`part_groups`): the blob grouped from both hands' parts and the bar is cut at the gap
between the hands, each hand's share keeps its fingers below the bar as its own parts
(handover seed 11), and each hand's fingers below the bar are grouped with its own palm
(handover seed 22); no benchmark or other test uses these seeds."""

from __future__ import annotations

import numpy as np
from test_bimanual import RIG

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualTracker


def test_a_hand_on_a_shared_bar_is_fitted_with_its_fingers_below_it() -> None:
    """Handover seed 11 (0.18 m hands, plain), frames 0-11: both hands hold the bar
    (wrists 0.21-0.25 m apart). The left hand's accepted fits are reported on at least
    10 of frames 1-11, each within 2 cm of its own wrist. Before, its share's region
    dropped the fingers below the bar (only skin an object borders was a part) and the
    hand was first reported on frame 10."""
    assert left_hand_fitted(seed=11, lengths=(0.18, 0.18), frames=12) >= 10


def left_hand_fitted(seed: int, lengths: tuple[float, float], frames: int) -> int:
    """On frames 1.. of a plain handover render, the frames on which the left hand is
    reported, each asserted an accepted model fit within 2 cm of its own wrist."""
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="handover", frames=frames, seed=seed, hand_lengths=lengths, background="plain"
    )
    found = 0
    with BimanualSource(cfg) as src:
        for k, fr in enumerate(src):
            o = tracker.observe(fr.without_truth()).hands[0]
            if k == 0 or not o.has_hand:
                continue
            wrist = fr.truth.hands[0].wrist_pose_left[:3, 3]
            assert "model_fitted" in o.flags, k
            assert np.linalg.norm(np.asarray(o.palm_pose)[:3, 3] - wrist) < 0.02, k
            found += 1
    return found


def test_both_hands_holding_one_bar_are_tracked() -> None:
    """Handover seed 22 (0.19 / 0.17 m hands, plain), frames 0-39: both hands hold the
    bar from frame 3, their wrists under 0.17 m apart on frames 21-39. Each hand is
    reported on at least 17 of those close frames, its palm within 3 cm of its own
    wrist (never the other hand's). Before, the larger palm's group took the other
    hand's fingers below the bar, differently in the two views, and the hands were
    reported on 6 and 7 of them."""
    lengths = (0.19, 0.17)
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="handover", frames=40, seed=22, hand_lengths=lengths, background="plain"
    )
    close, found = 0, [0, 0]
    with BimanualSource(cfg) as src:
        for fr in src:
            obs = tracker.observe(fr.without_truth())
            wrists = [h.wrist_pose_left[:3, 3] for h in fr.truth.hands]
            if np.linalg.norm(wrists[0] - wrists[1]) >= 0.17:
                continue
            close += 1
            for s, o in enumerate(obs.hands):
                if o.has_hand:
                    palm = np.asarray(o.palm_pose)[:3, 3]
                    assert np.linalg.norm(palm - wrists[s]) < 0.03, (fr.index, s)
                    found[s] += 1
    assert close == 19
    assert min(found) >= 17, found
