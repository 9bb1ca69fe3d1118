"""Each slot on its own hand while the hands hold one bar (`BimanualTracker` on handover
renders no benchmark or other test uses): two tracks never start on one hand's parts
either side of the bar, nor on a pair across the hands, and a hand whose fits are
rejected beside the other is not given the other hand's blob."""

from __future__ import annotations

import numpy as np
from test_bimanual import RIG

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualTracker


def _on_other_hand(tracker: BimanualTracker, truth: object) -> list[int]:
    """The tracked slots whose centre lies at least 3 cm nearer the other hand (the
    mean of its wrist and fingertips, truth) than its own."""
    hands = truth.hands  # type: ignore[attr-defined]
    centres = [np.vstack([h.tips_left, h.wrist_pose_left[:3, 3]]).mean(axis=0) for h in hands]
    out = []
    for s, slot in enumerate(tracker.slots):
        if slot.tracked and np.isfinite(slot.centre).all():
            d = [float(np.linalg.norm(slot.centre - c)) for c in centres]
            if d[1 - s] < d[s] - 0.03:
                out.append(s)
    return out


def _track(
    seed: int, lengths: tuple[float, float], frames: int, starts: tuple[int, int] = (0, 0)
) -> list[list[int]]:
    """Track the first ``frames`` frames of handover ``seed`` (clutter); per frame, the
    slots on the other hand (`_on_other_hand`), after asserting each slot is tracked on
    frame ``starts[slot]``."""
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="handover", frames=frames, seed=seed, hand_lengths=lengths, background="clutter"
    )
    wrong = []
    with BimanualSource(cfg) as src:
        for k, fr in enumerate(src):
            tracker.observe(fr.without_truth())
            for s, slot in enumerate(tracker.slots):
                assert slot.tracked or k != starts[s], (k, s)
            wrong.append(_on_other_hand(tracker, fr.truth))
    return wrong


def test_two_hands_holding_a_bar_start_each_on_its_own_hand() -> None:
    """Handover seed 21, frame 0: both hands hold the bar, the right hand's palm and
    fingers are two parts either side of it (9 cm apart), and one view's left hand paired
    with the other view's right palm triangulates at 0.22 m. Before, two tracks started on
    the right hand (that pair and its fingers). The right slot starts on frame 0, the left
    one on the left hand by frame 11 (frames 0-11: no slot on the other hand). (On frame
    0 the left hand's fingers below the bar in the left view do not join its palm: the
    clutter's colours hold part of the bar's, so its blob pair differs in area beyond
    ``start_ratio``; the greedy grouping had started it on its palm with the right
    hand's fingers.)"""
    assert _track(21, (0.17, 0.19), 12, starts=(11, 0)) == [[]] * 12


def test_a_hand_whose_fits_are_rejected_is_not_given_the_other_hands_blob() -> None:
    """Handover seed 12 (frames 0-49): the left hand's fits are rejected beside the bar
    while its blobs are found at its prediction; on frame 43 they merge with the right
    hand's in one view. Before, its gate had grown since its last accepted palm, and on
    frame 44 it took the right hand's blob 16 cm away (and kept it to the end)."""
    wrong = _track(12, (0.16, 0.2), 50)
    assert all(0 not in w for w in wrong), [k for k, w in enumerate(wrong) if 0 in w]
