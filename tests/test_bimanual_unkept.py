"""A side test that finds its hand of the other side, beside a hand whose identity was not
kept (`BimanualConfig.test_unkept`): the other hand's test decides (after a crossing
both slots may hold each other's hand: they swap) instead of a conflict at once; two
hands of one side are still flagged, once the second test agrees."""

from __future__ import annotations

import numpy as np
from test_bimanual import RIG

from handbridge.vision.bimanual import BimanualConfig, BimanualTracker


def _tracker(test_unkept: bool = True) -> BimanualTracker:
    """Both slots tracked; slot 0's side test says "other" early (its spare fits far
    better); slot 1 tested by nobody, its identity not kept since an accepted fit."""
    tracker = BimanualTracker(RIG, BimanualConfig(side_frames=4, test_unkept=test_unkept))
    for s, x in ((0, 0.15), (1, -0.15)):
        tracker.slots[s].start(s, np.array([x, 0.0, 0.5]), 0.0)
    sides = tracker.sides
    sides.start(0)
    sides.count[0], sides.cost[0] = 2, (2.0, 0.2)  # own rejected, spare 0.1 px
    tracker._kept = [False, False]
    assert sides.verdict(0) == "other" and not sides.running[1]
    return tracker


def test_the_unkept_hand_is_tested_before_a_conflict() -> None:
    tracker = _tracker()
    assert tracker._decide_sides() is None
    assert not tracker.conflict
    assert tracker.sides.running == [True, True]  # slot 1's test started, slot 0's waits
    # slot 1's spare fits it better too: both hold each other's side and swap
    tracker.sides.count[1], tracker.sides.cost[1] = 2, (2.0, 0.2)
    ids = [s.track_id for s in tracker.slots]
    assert tracker._decide_sides() == "swap"
    assert [s.track_id for s in tracker.slots] == ids[::-1] and not tracker.conflict


def test_two_hands_of_one_side_are_still_a_conflict() -> None:
    tracker = _tracker()
    tracker._decide_sides()
    tracker.sides.count[1], tracker.sides.cost[1] = 2, (0.2, 2.0)  # slot 1 is its side
    assert tracker._decide_sides() is None
    assert tracker.conflict


def test_a_kept_hand_beside_it_is_a_conflict_at_once() -> None:
    tracker = _tracker()
    tracker._kept = [False, True]
    tracker._decide_sides()
    assert tracker.conflict and not tracker.sides.running[1]


def test_off_gives_the_conflict_at_once() -> None:
    tracker = _tracker(test_unkept=False)
    tracker._decide_sides()
    assert tracker.conflict and not tracker.sides.running[1]
