"""Each hand's side on renders that start with the hands crossed (the layout guesses
both wrong): from the model fits of both sides, or from the detector's handedness where
it is installed; hands whose slots hold each other's hand after the crossing tested
again. Seeds 3, 8 and 9 (the benchmark uses 11 and up)."""

from __future__ import annotations

import numpy as np
from conftest import require_detector

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.stereo.defaults import default_rig
from handbridge.vision.bimanual import BimanualTracker
from handbridge.vision.detector import make_detector


def _track(
    seed: int, detector: str, frames: int = 12, lengths: tuple[float, float] = (0.18, 0.18)
) -> tuple[BimanualTracker, list[int], list[int]]:
    """Track ``frames`` frames of the crossing render ``seed`` (hand ``lengths`` [m]);
    per hand, the frames it was reported on its own hand and on the other (a swap:
    nearer the other's wrist)."""
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(default_rig(), models=models, detector=make_detector(detector))
    own, swapped = [0, 0], [0, 0]
    cfg = RenderConfig(sequence="crossing", frames=frames, seed=seed, hand_lengths=lengths)
    with BimanualSource(cfg) as src:
        for fr in src:
            truth = fr.truth
            obs = tracker.observe(fr.without_truth())
            for h in (0, 1):
                o = obs.hands[h]
                if not o.has_hand:
                    continue
                w = np.asarray(o.palm_pose)[:3, 3]
                d = [np.linalg.norm(w - truth.hands[k].wrist_pose_left[:3, 3]) for k in (0, 1)]
                if d[1 - h] < d[h]:
                    swapped[h] += 1
                else:
                    own[h] += 1
    return tracker, own, swapped


def test_crossed_hands_take_their_sides_by_the_model_fits() -> None:
    tracker, own, swapped = _track(3, "none")
    assert swapped == [0, 0]
    assert min(own) >= 3  # both reported once their sides were tested
    assert tracker.slots[0].centre[0] < tracker.slots[1].centre[0]  # left hand on -x


def test_crossed_hands_take_their_sides_by_the_detectors_handedness() -> None:
    require_detector()
    tracker, own, swapped = _track(9, "mediapipe")
    assert int(tracker.sides.votes.sum()) > 0  # the detector's handedness was used
    assert swapped == [0, 0]
    assert min(own) >= 3
    assert tracker.slots[0].centre[0] < tracker.slots[1].centre[0]


def test_hands_in_each_others_slots_are_tested_again_and_swapped() -> None:
    """Seed 8 (hands 0.18 and 0.20 m): through the crossing the slots take each other's
    hand, which neither model then fits (nothing reported, the sides in conflict);
    after 8 such frames both side tests run again and the hands swap slots (without
    the re-test: 0 frames found of 40)."""
    tracker, own, swapped = _track(8, "none", frames=40, lengths=(0.18, 0.20))
    assert not tracker.conflict  # resolved by the tests run again
    assert swapped == [0, 0]
    assert min(own) >= 15
