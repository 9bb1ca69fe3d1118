"""Wrong fits reported as a hand (`part_groups`, `blob_split.split_one_view`,
`BimanualTracker._trusted`): a hand holding the bar's end while the other hand reaches
the bar keeps its fingers below the bar (before, the other hand's group took them and
the palm alone above the bar was fitted 86 mm off its hand, handover 72), and a palm
held from before with nothing measured this frame (``palm_unreliable``) is not
reported on the other hand's accepted fit alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from test_bimanual import RIG

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualTracker
from handbridge.vision.blob_split import ViewHands
from handbridge.vision.blobs import Blob
from handbridge.vision.hand_assignment import Candidate
from handbridge.vision.observation import HandObservation


def test_the_hand_holding_the_bar_is_fitted_on_its_own_hand() -> None:
    """Handover seed 72 (0.21 / 0.18 m hands, plain), frames 0-11: the right hand holds
    the bar's end, the left reaches for it. Every reported hand lies within 5 cm of its
    own wrist, and the right hand is reported on at least 8 of the 12 frames. Before,
    the right hand was reported on 5 frames, each 86 mm off its wrist (its palm above
    the bar fitted alone)."""
    lengths = (0.21, 0.18)
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="handover", frames=12, seed=72, hand_lengths=lengths, background="plain"
    )
    found = [0, 0]
    with BimanualSource(cfg) as src:
        for fr in src:
            obs = tracker.observe(fr.without_truth())
            for s, o in enumerate(obs.hands):
                if not o.has_hand:
                    continue
                wrist = fr.truth.hands[s].wrist_pose_left[:3, 3]
                off = float(np.linalg.norm(np.asarray(o.palm_pose)[:3, 3] - wrist))
                assert off < 0.05, (fr.index, s, off)
                found[s] += 1
    assert found[1] >= 8, found


def _blob(u: float) -> Blob:
    return Blob(6000.0, (u, 240.0), 60.0, 40.0, 0.0, (int(u) - 50, 200, 100, 80), 0)


def _hand(x: float, flags: tuple[str, ...]) -> HandObservation:
    pose = np.eye(4)
    pose[:3, 3] = (x, 0.0, 0.6)
    return replace(HandObservation.no_hand(5, 0.3, "left", flags), has_hand=True, palm_pose=pose)


def test_a_held_palm_is_not_reported_on_the_other_hands_fit() -> None:
    """Two hands 30 cm apart on blobs of their own, the left fit accepted: the right
    palm, not confirmed by a fit, is reported when the tracker measured it this frame
    (from its tips or rim), not when it is only held from before (``palm_unreliable``).
    Before, both were reported."""
    tracker = BimanualTracker(RIG)
    views = [ViewHands([_blob(150.0), _blob(450.0)], None) for _ in (0, 1)]
    cands = (
        Candidate(0, 0, np.array([-0.15, 0.0, 0.6]), 0.0, 12000.0),
        Candidate(1, 1, np.array([0.15, 0.0, 0.6]), 0.0, 12000.0),
    )
    left = _hand(-0.15, ("model_fitted",))
    measured = _hand(0.15, ("predicted",))
    held = _hand(0.15, ("predicted", "palm_unreliable"))
    trusted = tracker._trusted([(left, cands[0]), (measured, cands[1])], views)
    assert trusted == [False, True]
    trusted = tracker._trusted([(left, cands[0]), (held, cands[1])], views)
    assert trusted == [False, False]
