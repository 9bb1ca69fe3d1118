"""A settled side test fits no more spares (`handbridge.vision.side_budget`): the verdict
and the frame it comes on are those of the full test, at fewer model fits."""

from __future__ import annotations

import numpy as np
from test_bimanual import RIG, _frame

from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.side_budget import settled
from handbridge.vision.side_test import SideTest


def test_a_settled_side_test_skips_the_spare_fit_of_its_last_frame() -> None:
    """Two skin ellipses (no hand model fits them: every fit costs ``miss_cost``): after
    3 of the 4 test frames the spare's cost (3) is at least ``ratio`` times the own's
    largest (0.6 x 4), so the verdict is "own" whatever the last spare fit costs: each
    hand's test fits the spare on 3 frames, not 4, and ends on the same frame."""
    tracker = BimanualTracker(RIG, BimanualConfig(side_frames=4, side_retest=0))
    fitted: list[tuple[int, int]] = []
    frame = [0]
    spare_measure = [t.measure for t in tracker.sides.spares]

    def counting(k: int):  # type: ignore[no-untyped-def]
        def measure(*args, **kwargs):  # type: ignore[no-untyped-def]
            fitted.append((frame[0], k))
            return spare_measure[k](*args, **kwargs)

        return measure

    for k, spare in enumerate(tracker.sides.spares):
        spare.measure = counting(k)  # type: ignore[method-assign]
    ended = []
    for k in range(8):
        frame[0] = k
        tracker.observe(_frame(k, [(0.15, 0.0, 0.5), (-0.15, 0.0, 0.5)]))
        ended.append(tuple(tracker.sides.running))
    assert all(tid >= 0 for tid in (tracker.slots[0].track_id, tracker.slots[1].track_id))
    # both tests ran frames 0-3 and ended on frame 3, as the full test does
    assert ended[:3] == [(True, True)] * 3 and ended[3] == (False, False), ended
    assert sorted(fitted) == [(f, k) for f in range(3) for k in (0, 1)], fitted
    assert tracker.spare_budget.total == [1, 1]


def test_settled_only_where_no_remaining_cost_changes_the_verdict_or_its_frame() -> None:
    """Exhaustively over costs on a grid in [0, miss_cost]: wherever `settled` says so,
    the test's verdict and the frame it comes on are the same for every cost of the
    spare's skipped and remaining fits (and the own model's remaining ones)."""
    grid = np.array([0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 1.0])
    test = SideTest((None, None), frames=4, ratio=0.6, miss_cost=1.0, early=2)  # type: ignore[arg-type]

    def outcome(own: list[float], other: list[float]) -> tuple[str | None, int]:
        """The verdict and the count it comes at, of per-frame costs ``own``, ``other``."""
        test.running[0], test.count[0] = True, 0
        test.cost[0] = 0.0
        test.votes[0] = 0
        for a, b in zip(own, other, strict=True):
            test.cost[0] += (a, b)
            test.count[0] += 1
            v = test.verdict(0)
            if v is not None:
                return v, test.count[0]
        return None, test.count[0]

    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        own = list(rng.choice(grid, 4))
        other = list(rng.choice(grid, 4))
        for k in range(4):  # frames counted before this one
            if outcome(own[:k], other[:k])[0] is not None:
                break  # the test ended before this frame
            own_now = float(sum(own[: k + 1]))
            if not settled(test, k, own_now, float(sum(other[:k])), 1):
                continue
            checked += 1
            want = outcome(own, other)
            for tail in rng.choice(grid, (20, 4 - k)):
                for own_tail in rng.choice(grid, (3, 3 - k)):
                    got = outcome(own[: k + 1] + list(own_tail), other[:k] + list(tail))
                    assert got == want and got[0] == "own", (own, other, k, tail, own_tail)
    assert checked > 20


def test_a_test_the_early_rule_ends_now_as_own_skips_the_spare_fit() -> None:
    """The own model fitted at 0.12 px on both of the first two frames, the spare
    rejected on the first (cost 1): on the second frame the early rule says "own" whatever
    the spare's fit costs (0.24 < 0.3 x 1), so it is settled, although the final rule's
    "own" (the spare at least 0.6 x the own's largest, 0.6 x 2.24) would not be."""
    test = SideTest((None, None), frames=4, ratio=0.6, miss_cost=1.0, early=2)  # type: ignore[arg-type]
    assert settled(test, 1, 0.24, 1.0, 1)
    # the spare's fit could still make it "other" or undecided: not settled
    assert not settled(test, 1, 0.24, 0.7, 1)
    # the first frame: the early rule does not apply yet, the final one may yet be "other"
    assert not settled(test, 0, 0.12, 0.0, 1)
