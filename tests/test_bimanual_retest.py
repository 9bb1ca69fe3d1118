"""Side tests run again while both hands go unfitted (`BimanualTracker._retest_sides`):
each time after twice as many frames, so that two hands never fitted (here two skin
ellipses, which no hand model fits) do not pay a spare model fit every few frames; and
not at all for a hand no model of either side fitted on its track (``retest_unfitted``
off, the default)."""

from __future__ import annotations

import itertools

from test_bimanual import RIG, _frame

from handbridge.vision.bimanual import BimanualConfig, BimanualTracker


def _test_starts(retest_unfitted: bool) -> list[tuple[int, int]]:
    """(frame, slot) of every side test started on 80 frames of two ellipses 0.3 m
    apart."""
    cfg = BimanualConfig(side_frames=4, side_retest=8, retest_unfitted=retest_unfitted)
    tracker = BimanualTracker(RIG, cfg)
    starts: list[tuple[int, int]] = []
    start = tracker.sides.start
    frame = [0]

    def counted(s: int) -> None:
        starts.append((frame[0], s))
        start(s)

    tracker.sides.start = counted  # type: ignore[method-assign]
    for k in range(80):
        frame[0] = k
        tracker.observe(_frame(k, [(0.15, 0.0, 0.5), (-0.15, 0.0, 0.5)]))
        assert tracker.slots[0].track_id >= 0 and tracker.slots[1].track_id >= 0
    return starts


def test_side_retests_back_off_while_no_fit_is_accepted() -> None:
    """Hands never fitted but tested again (``retest_unfitted``): both tests start with
    the tracks (frame 0), then run again after 8, 16 and 32 unfitted frames (not every 8
    frames: 10 times)."""
    starts = _test_starts(retest_unfitted=True)
    frames = sorted({k for k, _ in starts})
    assert sorted(starts) == [(k, s) for k in frames for s in (0, 1)]
    gaps = [b - a for a, b in itertools.pairwise(frames)]
    assert frames[0] == 0 and len(frames) == 4, frames
    assert gaps[1] >= 2 * gaps[0] - 1 and gaps[2] >= 2 * gaps[1] - 1, gaps


def test_hands_no_model_fitted_are_not_tested_again() -> None:
    """Neither model fitted either ellipse on its track: the tests of frame 0 are the only
    ones (each retest would pay both spares' cold searches again)."""
    assert sorted(_test_starts(retest_unfitted=False)) == [(0, 0), (0, 1)]
