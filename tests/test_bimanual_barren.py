"""A slot kept on a blob pair where no hand is (`BimanualTracker._barren_pair`): a
track caught by a pairing of one hand's blob in the left image with the other hand's
in the right (a phantom near the cameras, too small for a hand at its depth) lets go of
it, so that both hands start their own tracks."""

from __future__ import annotations

import numpy as np
import pytest
from test_bimanual import RIG, _frame

from handbridge.errors import ConfigError
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker

A, B = (0.15, 0.0, 0.55), (-0.10, 0.0, 0.55)  # the phantom of A-left with B-right: z 0.18


def _run(config: BimanualConfig, frames: int) -> BimanualTracker:
    """A hand at (0.05, 0, 0.22) for 3 frames (the right slot, by place), then gone and
    the two hands A and B in view: the right slot's prediction lies at the phantom."""
    tracker = BimanualTracker(RIG, config)
    for k in range(frames):
        hands = [None, (0.05, 0.0, 0.22)] if k < 3 else [A, B]
        tracker.observe(_frame(k, hands))
    return tracker


def test_a_track_on_a_phantom_pair_lets_go_and_both_hands_start() -> None:
    tracker = _run(BimanualConfig(side_frames=0), 30)
    assert all(s.tracked for s in tracker.slots)
    centres = [np.asarray(s.centre) for s in tracker.slots]
    assert np.linalg.norm(centres[0] - np.array(A)) < 0.05, centres
    assert np.linalg.norm(centres[1] - np.array(B)) < 0.05, centres


def test_barren_frames_zero_keeps_the_track_and_negative_is_refused() -> None:
    tracker = _run(BimanualConfig(side_frames=0, barren_frames=0), 30)
    assert tracker.slots[1].tracked and tracker.slots[1].centre[2] < 0.3
    with pytest.raises(ConfigError, match="barren_frames"):
        BimanualConfig(barren_frames=-1)
