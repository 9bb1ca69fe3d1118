"""Which side a new hand is: the side whose hand model fits it better (`SideTest`).

For the first ``frames`` frames of a new track, a spare tracker with the other side's
model measures the same blobs as the track's own tracker; each frame costs each tracker
its model fit's rms [px] when the fit is accepted, else ``miss_cost``. A mirror hand fits
a hand's silhouette and stereo tips badly (a right model on a left hand: rejected, or
two to three times the rms), so the summed costs name the side: ``"other"`` when the
other side's cost is below ``ratio`` times the own, ``"own"`` when the own is below
``ratio`` times the other's, else ``"own"`` (undecided keeps the side it has).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from handbridge.vision.tracker import HandTracker

Verdict = Literal["own", "other"]


def fit_cost(tracker: HandTracker, miss_cost: float) -> float:
    """[px] this frame's cost of ``tracker``'s fit: its rms when accepted, else
    ``miss_cost``."""
    rms = tracker.fit_rms
    return miss_cost if rms is None else float(rms)


class SideTest:
    """The side test of each hand slot (0 left, 1 right).

    Args:
        spares: a left-model and a right-model tracker (sharing the views), idle but
            for the tests: slot ``s``'s test runs ``spares[1 - s]``.
        frames: frames measured before the verdict.
        ratio: the cost ratio that decides (< 1).
        miss_cost: [px] a frame's cost of a rejected or missing fit.
    """

    def __init__(
        self,
        spares: tuple[HandTracker, HandTracker],
        frames: int = 4,
        ratio: float = 0.6,
        miss_cost: float = 1.0,
    ) -> None:
        self.spares = spares
        self.frames = frames
        self.ratio = ratio
        self.miss_cost = miss_cost
        self.cost = np.zeros((2, 2))  # [slot, own / other]
        self.count = [0, 0]
        self.running = [False, False]

    def start(self, s: int) -> None:
        """Slot ``s`` began a new track: its test starts over."""
        self.cost[s] = 0.0
        self.count[s] = 0
        self.running[s] = self.frames > 0
        self.spares[1 - s].forget()

    def stop(self, s: int) -> None:
        """Slot ``s``'s test ends (its track ended, or its side was decided)."""
        self.running[s] = False

    def spare(self, s: int) -> HandTracker:
        """The tracker of the other side's model for slot ``s``'s hand."""
        return self.spares[1 - s]

    def add(self, s: int, own: HandTracker) -> None:
        """One frame measured by slot ``s``'s tracker ``own`` and its spare."""
        self.cost[s, 0] += fit_cost(own, self.miss_cost)
        self.cost[s, 1] += fit_cost(self.spare(s), self.miss_cost)
        self.count[s] += 1

    def verdict(self, s: int) -> Verdict | None:
        """Slot ``s``'s side once its frames are measured (None before, or without a
        running test)."""
        if not self.running[s] or self.count[s] < self.frames:
            return None
        own, other = self.cost[s]
        return "other" if other < self.ratio * own else "own"


__all__ = ["SideTest", "Verdict", "fit_cost"]
