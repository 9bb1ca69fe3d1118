"""Side tests run again while both hands go unfitted (`BimanualTracker._retest_sides`):
each time after twice as many frames, so that two hands never fitted (here two skin
ellipses, which no hand model fits) do not pay a spare model fit every few frames."""

from __future__ import annotations

import itertools

from test_bimanual import RIG, _frame

from handbridge.vision.bimanual import BimanualConfig, BimanualTracker


def test_side_retests_back_off_while_no_fit_is_accepted() -> None:
    """80 frames of two ellipses 0.3 m apart: both tests start with the tracks (frame
    0), then run again after 8, 16 and 32 unfitted frames (not every 8 frames: 10 times)."""
    tracker = BimanualTracker(RIG, BimanualConfig(side_frames=4, side_retest=8))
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
    frames = sorted({k for k, _ in starts})
    assert sorted(starts) == [(k, s) for k in frames for s in (0, 1)]
    gaps = [b - a for a, b in itertools.pairwise(frames)]
    assert frames[0] == 0 and len(frames) == 4, frames
    assert gaps[1] >= 2 * gaps[0] - 1 and gaps[2] >= 2 * gaps[1] - 1, gaps
