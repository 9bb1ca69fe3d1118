"""Which side a new hand is: the detector's handedness where a keypoint detector runs,
else the side whose hand model fits it better (`SideTest`).

Where the track's tracker fuses a keypoint detector and it ran on a frame and is sure of
the hand's side (a view's side score above ``side_sure``), that frame is a vote for the
side it names and no spare fit runs (the detector tells handedness from the hand's
appearance, and costs far less than a second model fit). On the other frames of the
first ``frames`` of a new track, a spare tracker with the other side's model measures
the same blobs as the track's own tracker; each frame costs each tracker its model
fit's rms [px] when the fit is accepted, else ``miss_cost``. A mirror hand fits a hand's
silhouette and stereo tips badly (a right model on a left hand: rejected, or two to
three times the rms), so the summed costs name the side: ``"other"`` when the other
side's cost is below ``ratio`` times the own, else ``"own"`` (undecided keeps the side
it has). A clear case ends the test early, after ``early`` frames: one side's cost
below half ``ratio`` times the other's (a mirror model rejected on every frame while
the own fits). With detector votes among the frames, the votes decide: ``"other"``
when more name the other side than the own.

No fit goes below ``floor_px`` on these images (the pixel grid, the contour samples):
a frame whose own fit is accepted at an rms that the spare could beat (by ``ratio``)
only below that floor cannot vote for the other side, whatever the spare fits. There
the spare fit is not run and the frame counts as one the spare was rejected on (a
fit not run, as `fit_cost` counts a missing one): a hand its own model fits that well
is decided after ``early`` frames without a spare fit.

Nor does a mirror model fit a hand as closely as its own side's does: a frame whose own
fit is accepted below ``mirror_px`` (under the least rms a fit of the other side's model
reached on a hand) is no mirror fit, so the spare (then the hand's true side) would not
beat it either; that frame too runs no spare fit and counts the spare as rejected.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from handbridge.vision.blobs import Blob
from handbridge.vision.cold_pause import ColdPause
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
        side_sure: a detection's side counts as a vote when a view's side score
            exceeds this.
        early: frames after which a clear case (costs apart by half ``ratio``) is
            decided (``frames`` or more: never early).
        pause: the spares' cold search waits after a far miss while the hand's blobs
            stay put (`cold_pause`, as a lost hand's own search: a frame it waits costs
            ``miss_cost``, as a rejected fit), or None: never.
        floor_px: [px] the least rms a fit reaches: a frame whose own fit is accepted
            at an rms below ``floor_px / ratio`` runs no spare fit and counts the
            spare at ``miss_cost`` (0: the spare always fits).
        mirror_px: [px] an own fit accepted below this is no mirror model's fit: that
            frame runs no spare fit either and counts the spare at ``miss_cost`` (0:
            never).
    """

    def __init__(
        self,
        spares: tuple[HandTracker, HandTracker],
        frames: int = 4,
        ratio: float = 0.6,
        miss_cost: float = 1.0,
        side_sure: float = 0.8,
        early: int = 2,
        pause: ColdPause | None = None,
        floor_px: float = 0.0,
        mirror_px: float = 0.0,
    ) -> None:
        self.spares = spares
        self.frames = frames
        self.ratio = ratio
        self.miss_cost = miss_cost
        self.side_sure = side_sure
        self.early = early
        self.pause = pause
        self.floor_px = floor_px
        self.mirror_px = mirror_px
        self.sure = [0, 0]  # frames of each slot's test decided by its own fit alone
        self.cost = np.zeros((2, 2))  # [slot, own / other]
        self.votes = np.zeros((2, 2), int)  # [slot, own / other]: detector votes
        self.count = [0, 0]
        self.running = [False, False]
        self._runs = [0, 0]  # each slot's tracker's detector runs, last seen

    def start(self, s: int) -> None:
        """Slot ``s`` began a new track: its test starts over."""
        self.cost[s] = 0.0
        self.votes[s] = 0
        self.count[s] = 0
        self.sure[s] = 0
        self.running[s] = self.frames > 0
        self.spares[1 - s].forget()
        if self.pause is not None:
            self.pause.clear(s)

    def stop(self, s: int) -> None:
        """Slot ``s``'s test ends (its track ended, or its side was decided)."""
        self.running[s] = False

    def spare(self, s: int) -> HandTracker:
        """The tracker of the other side's model for slot ``s``'s hand."""
        return self.spares[1 - s]

    def measure(
        self,
        s: int,
        own: HandTracker,
        left: np.ndarray,
        right: np.ndarray,
        blobs: tuple[Blob, Blob],
        index: int,
        t: float,
        flags: tuple[str, ...],
        exclude: tuple[np.ndarray | None, np.ndarray | None],
        centre: np.ndarray | None = None,
    ) -> None:
        """One frame of slot ``s``'s test, after its tracker ``own`` measured the hand
        on ``blobs`` (left, right): the detector's vote when it ran this frame and is
        sure, else the spare tracker measures the same blobs (``exclude``: the other
        hand's pixels per view; ``centre``: (3,) [m] their triangulated centre, for the
        spare's cold pause) and both fits' costs add up. Nothing when the slot's test
        is not running."""
        if not self.running[s]:
            return
        side = self.detected_side(s, own)
        if side is not None:
            self.votes[s, 0 if side == own.config.side else 1] += 1
            self.count[s] += 1
            return
        if self.beyond_spare(own):  # no spare fit could vote for the other side
            self.cost[s, 0] += fit_cost(own, self.miss_cost)
            self.cost[s, 1] += self.miss_cost
            self.count[s] += 1
            self.sure[s] += 1
            return
        spare = self.spare(s)
        # The spare's cold step, when due, may wait after its own far miss (`cold_pause`).
        pause = self.pause if centre is not None else None
        due = pause is not None and spare.cold_due(t)
        waits = pause is not None and centre is not None and pause.waits(s, due, centre)
        spare.measure(
            left, right, blobs[0], blobs[1], index, t, flags, {},
            exclude=exclude, adapt=False, cold=not waits,
        )  # fmt: skip
        if due and not waits and pause is not None and centre is not None:
            pause.ran(s, spare.tried_rms, centre)
        self.add(s, own)

    def beyond_spare(self, own: HandTracker) -> bool:
        """Whether ``own``'s fit this frame is accepted at an rms that a spare fit
        would have to beat by ``ratio`` below ``floor_px`` (which no fit reaches), or
        below ``mirror_px`` (which no mirror model's fit reaches: the own model is the
        hand's side)."""
        rms = own.fit_rms
        if rms is None:
            return False
        return float(rms) * self.ratio < self.floor_px or float(rms) < self.mirror_px

    def detected_side(self, s: int, own: HandTracker) -> str | None:
        """The side the detector of slot ``s``'s tracker ``own`` named, when it ran
        since the last call and a view's side score exceeds ``side_sure``; else None."""
        fusion = own.fusion
        if fusion is None:
            return None
        ran = fusion.runs != self._runs[s]
        self._runs[s] = fusion.runs
        det = None if fusion.last is None else fusion.last.detection
        if not ran or det is None:
            return None
        if max(det.left.side_score, det.right.side_score) <= self.side_sure:
            return None
        return str(det.side)

    def add(self, s: int, own: HandTracker) -> None:
        """One frame measured by slot ``s``'s tracker ``own`` and its spare."""
        self.cost[s, 0] += fit_cost(own, self.miss_cost)
        self.cost[s, 1] += fit_cost(self.spare(s), self.miss_cost)
        self.count[s] += 1

    def verdict(self, s: int) -> Verdict | None:
        """Slot ``s``'s side once its frames are measured (None before, or without a
        running test)."""
        if not self.running[s] or self.count[s] < min(self.early, self.frames):
            return None
        if self.votes[s].any():
            if self.count[s] < self.frames:
                return None
            return "other" if self.votes[s, 1] > self.votes[s, 0] else "own"
        own, other = self.cost[s]
        if self.count[s] < self.frames:  # early: only a clear case
            clear = 0.5 * self.ratio
            return "other" if other < clear * own else "own" if own < clear * other else None
        return "other" if other < self.ratio * own else "own"


__all__ = ["SideTest", "Verdict", "fit_cost"]
