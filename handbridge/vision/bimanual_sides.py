"""A two-hand tracker's sides (`SidesMixin` of `BimanualTracker`).

A new track whose side is known by elimination needs no side test; otherwise its side
test (`side_test`) decides: a hand of the other side moves to the free slot, two hands
of each other's sides swap, one verdict of each on one side both is a conflict. Both
hands unfitted ``side_retest`` frames in a row run their tests again, backing off.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Literal

from handbridge.vision.bimanual_config import BimanualConfig
from handbridge.vision.cold_pause import ColdPause
from handbridge.vision.hand_assignment import HandSlot
from handbridge.vision.side_test import SideTest
from handbridge.vision.tracker import HandTracker


class SidesMixin:
    """The side decisions of `BimanualTracker` (its state, declared here)."""

    config: BimanualConfig
    slots: tuple[HandSlot, HandSlot]
    trackers: tuple[HandTracker, HandTracker]
    sides: SideTest
    cold_pause: ColdPause
    conflict: bool
    frames_seen: list[int]
    _retesting: bool
    _found_conflict: bool
    _retests: int
    _unconfirmed: list[int]
    _kept: list[bool]
    _barren: list[int]
    _last_ids: list[int]

    def _side_known(self, s: int, new: list[bool]) -> bool:
        """Whether slot ``s``'s new track needs no side test (``side_by_elimination``):
        the other slot's hand is tracked on, its side settled (no test running, no
        conflict) and its identity kept since its last accepted fit (`_keep_identities`:
        apart from any other hand since), so the new hand is the other one."""
        o = 1 - s
        return bool(
            self.config.side_by_elimination
            and self.slots[o].tracked
            and not new[o]
            and self._kept[o]
            and not self.conflict
            and not self.sides.running[o]
        )

    def _retest_sides(self) -> None:
        """Both tracked hands measured on their blobs ``side_retest`` frames in a row
        without an accepted model fit (or one, with the sides in conflict: the models
        may be of the wrong sides, the hands exchanged slots while unconfirmed): both
        hands' side tests run again, each time after twice as many frames (at most 16
        times ``side_retest``) until a hand's model fit is accepted. A hand whose
        identity was kept since its last accepted fit (`_keep_identities`) counts as
        fitted."""
        n = self.config.side_retest
        # both hands unfitted (each slot may hold the other's hand), or one beside a
        # side conflict: one hand's poor fits alone do not hide the other's meanwhile
        # a hand whose identity was kept since an accepted fit has its side confirmed
        counts = [0 if k else u for k, u in zip(self._kept, self._unconfirmed, strict=True)]
        worst = max(counts) if self.conflict else min(counts)
        if n <= 0 or worst < n << min(self._retests, 4) or any(self.sides.running):
            return
        self._retests += 1
        for s in (0, 1):
            if self.slots[s].tracked:
                self.sides.start(s)
        # a conflict stays flagged until the tests run again decide (`_decide_sides`)
        self._retesting, self._found_conflict = True, False
        self._unconfirmed = [0, 0]

    def _decide_sides(self) -> int | Literal["swap"] | None:
        """Act on the side tests (`side_test`): a hand of the other side moves to the
        free slot, two hands of each other's sides swap, a hand of its own side stays;
        one hand of each verdict on one side both is a conflict (``side_conflict``);
        a hand of the other side beside one whose identity was not kept starts that
        one's test first (``test_unkept``).
        Returns the slot a hand moved to, "swap" when both swapped, else None."""
        v = [self.sides.verdict(s) for s in (0, 1)]
        for s in (0, 1):
            o = 1 - s
            if v[s] != "other":
                if v[s] == "own":
                    self.sides.stop(s)
                continue
            if not self.slots[o].tracked:  # the hand moves to its own slot
                self._swap_slots()
                self.trackers, self.sides.spares = _exchange(self.trackers, self.sides.spares, o)
                self.sides.stop(0)
                self.sides.stop(1)
                self.conflict = self._retesting = False
                return o
            if v[o] == "other":  # both are the other side: they swap
                self._swap_slots()
                self.trackers, self.sides.spares = self.sides.spares, self.trackers
                self.sides.stop(0)
                self.sides.stop(1)
                self.conflict = self._retesting = False
                return "swap"
            if v[o] is None and self.sides.running[o]:
                continue  # wait for the other hand's verdict
            if v[o] is None and self.config.test_unkept and not self._kept[o]:
                # the other hand's side is not vouched for (no accepted fit apart from
                # this hand since): it may hold this hand's side, its test decides
                self.sides.start(o)
                continue
            self.conflict = True  # both hands fit one side best: keep them, flagged
            self._found_conflict = True
            self.sides.stop(s)
        if self._retesting and not any(self.sides.running):
            # the tests run again have ended: the conflict stands if they found it again
            self._retesting = False
            self.conflict = self._found_conflict
        return None

    def _swap_slots(self) -> None:
        """Move each hand's track to the other slot (a young track's side corrected);
        both trackers start over (their models are of the wrong side for it)."""
        a, b = self.slots
        names = [f.name for f in fields(HandSlot) if f.name != "side"]
        for name in names:
            va, vb = getattr(a, name), getattr(b, name)
            setattr(a, name, vb)
            setattr(b, name, va)
        for tr in self.trackers:
            tr.forget()
        self.frames_seen.reverse()
        self._last_ids.reverse()
        self._unconfirmed.reverse()
        self._barren.reverse()
        self._kept = [False, False]
        self._clear_pauses()  # both trackers start over

    def _clear_pauses(self) -> None:
        """Neither hand's cold search waits (`cold_pause`, a share's misses), nor
        either spare's."""
        for pause in (self.cold_pause, self.sides.pause):
            if pause is not None:
                pause.clear(0)
                pause.clear(1)


def _exchange(
    mains: tuple[HandTracker, HandTracker], spares: tuple[HandTracker, HandTracker], k: int
) -> tuple[tuple[HandTracker, HandTracker], tuple[HandTracker, HandTracker]]:
    """``mains`` and ``spares`` with their trackers of slot ``k`` exchanged."""
    m, p = list(mains), list(spares)
    m[k], p[k] = p[k], m[k]
    return (m[0], m[1]), (p[0], p[1])
