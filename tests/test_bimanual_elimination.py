"""A new track beside a hand whose side is settled takes its slot's side untested."""

from __future__ import annotations

import pytest

from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.hand_assignment import AssignmentConfig
from tests.test_bimanual import RIG, _frame


@pytest.mark.parametrize("eliminate", [True, False])
def test_a_hand_back_beside_a_kept_hand_is_not_side_tested(eliminate: bool) -> None:
    cfg = BimanualConfig(assignment=AssignmentConfig(hold=0.3), side_by_elimination=eliminate)
    tracker = BimanualTracker(RIG, cfg)
    a, b = (0.12, 0.0, 0.5), (-0.12, 0.0, 0.5)
    tracker.observe(_frame(0, [a, b]))
    assert tracker.sides.running == [True, True]  # both new: both tested
    for k in range(1, 12):  # the left hand gone past its hold: dropped
        tracker.observe(_frame(k, [None, b]))
    assert tracker.slots[0].track_id == -1
    tracker.sides.stop(1)  # the right hand's side settled,
    tracker._kept[1] = True  # its identity kept since an accepted fit (set by hand:
    # no model fits these ellipses), and it stays apart from the other hand
    obs = tracker.observe(_frame(12, [a, b]))
    assert "new_track" in obs.hands[0].flags
    assert tracker.sides.running[0] is (not eliminate)
    assert tracker._kept[1]
