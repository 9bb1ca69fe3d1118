"""The side test: the side whose model fits a new hand better names it."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, cast

import pytest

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
    test = SideTest(_trackers(left_spare, right_spare), frames=3, early=3)
    test.start(0)  # slot 0 (left): its spare is the right-model tracker
    assert right_spare.forgot == 1 and test.spare(0) is cast(HandTracker, right_spare)
    for _ in range(3):
        assert test.verdict(0) is None
        own.fit_rms, right_spare.fit_rms = None, 0.15  # the left model is rejected
        test.add(0, cast(HandTracker, own))
    assert test.verdict(0) == "other"
    test.stop(0)
    assert test.verdict(0) is None


def test_a_clear_case_is_decided_early() -> None:
    left_spare, right_spare, own = _Fit(), _Fit(), _Fit()
    test = SideTest(_trackers(left_spare, right_spare), frames=4, early=2)
    test.start(1)
    own.fit_rms, left_spare.fit_rms = 0.15, None  # the mirror model rejected
    test.add(1, cast(HandTracker, own))
    assert test.verdict(1) is None
    test.add(1, cast(HandTracker, own))
    assert test.verdict(1) == "own"  # after 2 of 4 frames
    test.start(1)
    for rms_own, rms_other in ((0.2, 0.15), (0.2, 0.16)):  # about the same: waits
        own.fit_rms, left_spare.fit_rms = rms_own, rms_other
        test.add(1, cast(HandTracker, own))
    assert test.verdict(1) is None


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


class _Score:
    def __init__(self, score: float) -> None:
        self.side_score = score


class _Detection:
    def __init__(self, side: str, score: float) -> None:
        self.side = side
        self.left = _Score(score)
        self.right = _Score(0.5)


class _Fusion:
    """A tracker's detector stage as the side test reads it: its runs and last pair."""

    def __init__(self) -> None:
        self.runs = 0
        self.last: Any = None

    def ran(self, side: str | None, score: float = 0.95) -> None:
        self.runs += 1
        det = None if side is None else _Detection(side, score)
        self.last = SimpleNamespace(detection=det)


class _Tracker(_Fit):
    """A slot's tracker with a detector fused (its side as configured)."""

    def __init__(self, side: str) -> None:
        super().__init__()
        self.config = SimpleNamespace(side=side)
        self.fusion = _Fusion()
        self.measured = 0

    def measure(self, *args: Any, **kwargs: Any) -> None:
        self.measured += 1


def _measure(test: SideTest, s: int, own: _Tracker) -> None:
    blobs: Any = (None, None)
    test.measure(s, cast(HandTracker, own), None, None, blobs, 0, 0.0, (), (None, None))  # type: ignore[arg-type]


def test_the_detectors_handedness_decides_without_a_spare_fit() -> None:
    """Where the detector runs and is sure, its side names the hand (a left hand in the
    right slot goes to the other side) and the other side's model is not fitted."""
    left_spare, right_spare = _Tracker("left"), _Tracker("right")
    test = SideTest(_trackers(left_spare, right_spare), frames=3)
    own = _Tracker("right")
    test.start(1)
    for _ in range(3):
        own.fit_rms = 0.1  # the fit alone would keep the right side
        own.fusion.ran("left")
        _measure(test, 1, own)
    assert test.verdict(1) == "other"
    assert left_spare.measured == 0  # no spare fit ran
    test.start(1)
    for _ in range(3):
        own.fusion.ran("right")
        _measure(test, 1, own)
    assert test.verdict(1) == "own"


def test_an_unsure_or_absent_detection_falls_back_to_the_fits() -> None:
    left_spare, right_spare = _Tracker("left"), _Tracker("right")
    test = SideTest(_trackers(left_spare, right_spare), frames=2)
    own = _Tracker("left")
    test.start(0)
    own.fusion.ran("right", score=0.6)  # not sure: no vote
    own.fit_rms, right_spare.fit_rms = None, 0.1
    _measure(test, 0, own)
    _measure(test, 0, own)  # the detector did not run this frame: no vote either
    assert right_spare.measured == 2
    assert test.verdict(0) == "other"  # by the fits: the left model was rejected


def test_an_own_fit_no_mirror_can_beat_runs_no_spare_fit() -> None:
    """An own fit accepted below ``floor_px / ratio`` (0.1 / 0.6 px) leaves the spare
    unfitted and counts it rejected: such a hand is its own side after ``early``
    frames; a fit above it (or rejected) still runs the spare, and ``floor_px`` 0
    always does."""
    left_spare, right_spare = _Tracker("left"), _Tracker("right")
    test = SideTest(_trackers(left_spare, right_spare), frames=4, early=2, floor_px=0.1)
    own = _Tracker("right")
    own.fusion = None  # type: ignore[assignment]
    test.start(1)
    own.fit_rms = 0.12  # 0.12 * 0.6 < 0.1: no mirror fit reaches 0.072 px
    _measure(test, 1, own)
    assert left_spare.measured == 0 and test.verdict(1) is None
    _measure(test, 1, own)
    assert left_spare.measured == 0 and test.sure[1] == 2
    assert test.verdict(1) == "own"  # after 2 of 4 frames, as with the mirror rejected
    test.start(1)
    for rms in (0.2, None):  # above the floor's reach, or rejected: the spare fits
        own.fit_rms, left_spare.fit_rms = rms, 0.15
        _measure(test, 1, own)
    assert left_spare.measured == 2 and test.sure[1] == 0
    test = SideTest(_trackers(left_spare, right_spare), frames=4, early=2)
    test.start(1)
    own.fit_rms = 0.12
    _measure(test, 1, own)
    assert left_spare.measured == 3  # floor_px 0: the spare always fits


def test_an_own_fit_closer_than_any_mirror_fit_runs_no_spare_fit() -> None:
    """An own fit accepted below ``mirror_px`` (0.25 px) is no mirror model's fit: the
    spare is not fitted and counts as rejected, so the hand is its own side after
    ``early`` frames; at or above it (or rejected) the spare fits as before, and with
    ``mirror_px`` 0 (as the floor alone) a 0.2 px fit still runs the spare."""
    left_spare, right_spare = _Tracker("left"), _Tracker("right")
    test = SideTest(
        _trackers(left_spare, right_spare), frames=4, early=2, floor_px=0.09, mirror_px=0.25
    )
    own = _Tracker("left")
    own.fusion = None  # type: ignore[assignment]
    test.start(0)  # slot 0 (left): its spare is the right-model tracker
    for rms in (0.2, 0.24):  # above the floor's reach (0.15 px), below mirror_px
        own.fit_rms = rms
        _measure(test, 0, own)
    assert right_spare.measured == 0 and test.sure[0] == 2
    assert test.verdict(0) == "own"  # after 2 of 4 frames
    test.start(0)
    for rms in (0.25, None):  # not below mirror_px, or rejected: the spare fits
        own.fit_rms, right_spare.fit_rms = rms, 0.15
        _measure(test, 0, own)
    assert right_spare.measured == 2 and test.sure[0] == 0
    test = SideTest(_trackers(left_spare, right_spare), frames=4, early=2, floor_px=0.09)
    test.start(0)
    own.fit_rms = 0.2
    _measure(test, 0, own)
    assert right_spare.measured == 3  # mirror_px 0: only the floor skips


def test_side_mirror_px_must_not_be_negative() -> None:
    from handbridge.errors import ConfigError
    from handbridge.vision.bimanual_config import BimanualConfig

    with pytest.raises(ConfigError, match=r"side_mirror_px must be >= 0 \[px\], got -0.1"):
        BimanualConfig(side_mirror_px=-0.1)
