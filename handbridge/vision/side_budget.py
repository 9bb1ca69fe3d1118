"""A side test's spare fits skipped once they cannot change its verdict (`SpareBudget`).

A new track's side test (`side_test.SideTest`) fits the hand with the other side's model
on each of its ``frames`` frames, a second model fit per frame (about a tenth of the
two-hand tracker's time, more where the spare's cold search fails on every frame). Each
frame's cost of a fit lies in [0, ``miss_cost``] px (its rms, or ``miss_cost`` when
rejected), so after a few frames of a hand that its own model fits and the spare does
not, the verdict is settled: whatever the remaining spare fits cost, the test ends with
``"own"`` on the same frame as it would with them. From then on the spare fit is not
run and the frame counts it at ``miss_cost`` (a fit not run, as `side_test.fit_cost`
counts a missing one). A verdict of ``"other"`` is never settled so: the spare then takes
over the hand and needs its own fits. Tests with detector votes run as before.
"""

from __future__ import annotations

from handbridge.vision.side_test import SideTest, fit_cost
from handbridge.vision.tracker import HandTracker


class SpareBudget:
    """Per hand slot (0 left, 1 right), the spare fits of its running side test that
    were not run (counted at ``miss_cost``)."""

    def __init__(self) -> None:
        self.skipped = [0, 0]  # spare fits not run in each slot's running test
        self.total = [0, 0]  # spare fits not run in each slot, all tests

    def skip(self, test: SideTest, s: int, own: HandTracker) -> bool:
        """After slot ``s``'s tracker ``own`` measured this frame: True when its side
        test's verdict is settled (`settled`), this frame then counted with the spare's
        cost at ``miss_cost`` and no spare fit; False (nothing done) otherwise."""
        if test.count[s] == 0:  # a test (re)started: nothing skipped in it yet
            self.skipped[s] = 0
        if not test.running[s] or own.fusion is not None or test.votes[s].any():
            return False
        m = float(test.miss_cost)
        own_now = float(test.cost[s, 0]) + fit_cost(own, m)
        # the spare's summed cost of the frames it was fitted (skipped ones count m)
        other_known = float(test.cost[s, 1]) - m * self.skipped[s]
        if not settled(test, test.count[s], own_now, other_known, self.skipped[s] + 1):
            return False
        test.cost[s, 0] = own_now
        test.cost[s, 1] += m
        test.count[s] += 1
        self.skipped[s] += 1
        self.total[s] += 1
        return True


def settled(test: SideTest, count: int, own_now: float, other_known: float, unknown: int) -> bool:
    """Whether a side test whose ``count`` frames so far, with this one, cost its own model
    ``own_now`` and the spare ``other_known`` plus ``unknown`` fits of any cost in
    [0, ``miss_cost``] (this frame's among them), ends ``"own"`` at the same frame whatever
    those and the remaining frames' costs: the early rule's "own" on this frame for every
    outcome (the test ends here), or else the final rule's "own" for every outcome, the
    early rule's "other" never, and its "own" either now for every outcome or never."""
    m, n, ratio = float(test.miss_cost), int(test.frames), float(test.ratio)
    k = count + 1  # frames counted after this one
    if k > n:
        return False
    clear = 0.5 * ratio
    first = max(k, min(test.early, n))  # the counts the early rule applies at
    if first == k < n and own_now < clear * other_known:
        # the early rule's "own" on this frame whatever this spare fit costs (the
        # spare's least cost already exceeds the own's over half ``ratio``): the test
        # ends now, so the final rule never applies
        return True
    own_max = own_now + m * (n - k)  # the own model's cost at the end, at most
    if other_known < ratio * own_max:  # "other" (or undecided) remains possible
        return False
    if first > n - 1:
        return True
    # the early "own": at every count from this one on, never (the spare's cost at its
    # largest and the own cost at its least), or now whatever the spare's cost
    other_max = other_known + m * (unknown + (n - 1 - k))
    never = own_now >= clear * other_max
    now = first == k and own_now < clear * other_known
    return never or now


__all__ = ["SpareBudget", "settled"]
