"""The side test: the side whose model fits a new hand better names it."""

from __future__ import annotations

from typing import Any, cast

from handbridge.vision.side_test import SideTest
from handbridge.vision.tracker import HandTracker


class _Fit:
    """A tracker's fit as the side test reads it (rms [px] or None: rejected)."""

    def __init__(self) -> None:
        self.fit_rms: float | None = None
        self.forgot = 0

    def forget(self) -> None:
        self.forgot += 1


def _trackers(*fits: _Fit) -> Any:
    return tuple(cast(HandTracker, f) for f in fits)


def test_the_better_fitting_side_wins_after_its_frames() -> None:
    left_spare, right_spare, own = _Fit(), _Fit(), _Fit()
    test = SideTest(_trackers(left_spare, right_spare), frames=3)
    test.start(0)  # slot 0 (left): its spare is the right-model tracker
    assert right_spare.forgot == 1 and test.spare(0) is cast(HandTracker, right_spare)
    for _ in range(3):
        assert test.verdict(0) is None
        own.fit_rms, right_spare.fit_rms = None, 0.15  # the left model is rejected
        test.add(0, cast(HandTracker, own))
    assert test.verdict(0) == "other"
    test.stop(0)
    assert test.verdict(0) is None


def test_own_side_kept_unless_clearly_worse() -> None:
    left_spare, right_spare, own = _Fit(), _Fit(), _Fit()
    test = SideTest(_trackers(left_spare, right_spare), frames=2)
    test.start(1)  # slot 1 (right): its spare is the left-model tracker
    for rms_own, rms_other in ((0.2, 0.15), (0.2, 0.16)):  # about the same: undecided
        own.fit_rms, left_spare.fit_rms = rms_own, rms_other
        test.add(1, cast(HandTracker, own))
    assert test.verdict(1) == "own"
    test.start(1)
    for _ in range(2):
        own.fit_rms, left_spare.fit_rms = 0.15, 0.45  # the mirror fits 3x worse
        test.add(1, cast(HandTracker, own))
    assert test.verdict(1) == "own"
