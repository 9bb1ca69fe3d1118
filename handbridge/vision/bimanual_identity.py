"""Whether a two-hand tracker's measurement is its hand's (`IdentityMixin` of
`BimanualTracker`).

A palm off its blobs or jumped from its prediction is not this hand this frame (unless its
anchor, not its fit, is stale); of two palms on one hand the one further from its
prediction is dropped; an unconfirmed palm is reported only where it cannot lie on the
other hand (`_trusted`); a slot's identity is kept since its last accepted fit while the
hand stays apart from the other (`_apart`, `_keep_identities`).
"""

from __future__ import annotations

import numpy as np

from handbridge.vision.bimanual_blobs import box_gap
from handbridge.vision.bimanual_config import BimanualConfig
from handbridge.vision.blob_split import ViewHands
from handbridge.vision.hand_assignment import Candidate, HandSlot
from handbridge.vision.observation import HandObservation
from handbridge.vision.side_test import SideTest
from handbridge.vision.tracker import HandTracker


class IdentityMixin:
    """The identity checks of `BimanualTracker` (its state, declared here)."""

    config: BimanualConfig
    slots: tuple[HandSlot, HandSlot]
    trackers: tuple[HandTracker, HandTracker]
    sides: SideTest
    conflict: bool
    _kept: list[bool]

    def _off(
        self, s: int, o: HandObservation, c: Candidate, new: bool, t: float, alone: bool
    ) -> bool:
        """Whether slot ``s``'s measured palm is not on its blobs: further than the
        hand's length from the candidate's centre, or (with its anchor) off the
        candidate or jumped from the slot's prediction, unless the anchor is the
        one at fault (`_stale_anchor`)."""
        if not o.has_hand:
            return False
        slot, acfg = self.slots[s], self.config.assignment
        palm = np.asarray(o.palm_pose[:3, 3])
        if np.linalg.norm(palm - c.centre) > float(self.trackers[s].model.hand_length):
            return True
        if slot.anchor is None or new:
            return False
        centre = palm + slot.anchor
        off = bool(
            np.linalg.norm(centre - c.centre) > 2.0 * acfg.gate
            or np.linalg.norm(centre - slot.predict(t)) > slot.jump_limit(t, acfg)
        )
        return off and not (alone and self._stale_anchor(s, o, c, t))

    def _stale_anchor(self, s: int, o: HandObservation, c: Candidate, t: float) -> bool:
        """Whether slot ``s``'s anchor, not its fit, is wrong: the fit was accepted,
        its wrist lies within ``anchor_reach`` hand lengths of its blobs' centre (the
        offset a hand's blobs have from its wrist) and that centre within the track's
        jump limit of its prediction (the blobs are this hand's). Its anchor is then
        relearnt from this fit (its blobs hold this hand alone)."""
        reach = self.config.anchor_reach * float(self.trackers[s].model.hand_length)
        slot, acfg = self.slots[s], self.config.assignment
        wrist = np.asarray(o.palm_pose[:3, 3])
        return bool(
            "model_fitted" in o.flags
            and np.linalg.norm(c.centre - wrist) <= reach
            and np.linalg.norm(c.centre - slot.predict(t)) <= slot.jump_limit(t, acfg)
        )

    def _duplicates(
        self, measured: list[tuple[HandObservation, Candidate] | None], t: float
    ) -> list[int]:
        """The slot to drop when both hands' palms lie within ``min_separation`` of
        each other (two fits of one hand): the one further from its own prediction
        (its blob centre for a new track); else none."""
        a, b = measured
        if a is None or b is None or not (a[0].has_hand and b[0].has_hand):
            return []
        palms = [np.asarray(m[0].palm_pose[:3, 3]) for m in (a, b)]
        if np.linalg.norm(palms[0] - palms[1]) >= self.config.min_separation:
            return []
        jump = [float(np.linalg.norm(palms[s] - self.slots[s].predict(t))) for s in (0, 1)]
        return [0 if jump[0] > jump[1] else 1]

    def _trusted(
        self, measured: list[tuple[HandObservation, Candidate] | None], views: list[ViewHands]
    ) -> list[bool]:
        """Per slot, whether its palm is reported without an accepted model fit: the
        other hand's fit accepted this frame, both hands' blobs their own (none split,
        none the front hand's) and the two palms at least ``unconfirmed_apart`` apart
        (then the unconfirmed palm cannot lie on the other hand), and its own palm measured
        this frame (not ``palm_unreliable``: a palm held from before with nothing to
        measure it on was reported 86-102 mm off its hand, handover 41)."""
        out = [False, False]
        if not all(m is not None and m[0].has_hand for m in measured) or self.conflict:
            return out
        (oa, ca), (ob, cb) = measured  # type: ignore[misc]
        for vh, ja, jb in ((views[0], ca.left, cb.left), (views[1], ca.right, cb.right)):
            if {ja, jb} & (set(vh.split) | set(vh.front)):
                return out
        gap = float(np.linalg.norm(oa.palm_pose[:3, 3] - ob.palm_pose[:3, 3]))
        if gap < self.config.unconfirmed_apart:
            return out
        fitted = ["model_fitted" in o.flags for o in (oa, ob)]
        held = ["palm_unreliable" in o.flags for o in (oa, ob)]
        return [fitted[1] and not held[0], fitted[0] and not held[1]]

    def _apart(
        self, s: int, views: list[ViewHands], cands: list[Candidate], chosen: list[int], t: float
    ) -> bool:
        """Whether slot ``s``'s hand is apart from the other hand this frame: measured on
        blobs of its own (none split, none the front hand's), no blob of the other hand
        within a region margin of its blob in either image, and its centre at least
        ``unconfirmed_apart`` from the other hand's (its blobs' centre, else its
        prediction while it is tracked). A hand not measured is apart while the two
        hands' predictions lie that far apart."""
        o = 1 - s
        other = self.slots[o]
        limit = self.config.unconfirmed_apart
        if chosen[s] < 0:
            if not self.slots[s].tracked or not other.tracked:
                return True
            gap = np.linalg.norm(self.slots[s].predict(t) - other.predict(t))
            return bool(gap >= limit)
        c = cands[chosen[s]]
        m = 2 * self.config.tracker.roi_margin
        for k, v in enumerate(views):
            j = c.left if k == 0 else c.right
            if j in v.split or j in v.front:
                return False
            if chosen[o] >= 0:
                jo = cands[chosen[o]].left if k == 0 else cands[chosen[o]].right
                if box_gap(v.blobs[j].bbox, v.blobs[jo].bbox) <= m:
                    return False
        if chosen[o] >= 0:
            centre = cands[chosen[o]].centre
        elif other.tracked:
            centre = other.predict(t)
        else:
            return True
        return bool(np.linalg.norm(c.centre - centre) >= limit)

    def _keep_identities(
        self,
        measured: list[tuple[HandObservation, Candidate] | None],
        chosen: list[int],
        apart: list[bool],
    ) -> None:
        """Each slot's identity kept since its last accepted model fit: set by an
        accepted fit, kept while the hand stays apart from the other (`_apart`, also
        while held), lost when it is not (a hand beside, behind or merged with the
        other may have changed hands), when its palm is rejected this frame, or while
        a side test runs or the sides are in conflict."""
        for s in (0, 1):
            m = measured[s]
            fitted = m is not None and m[0].has_hand and "model_fitted" in m[0].flags
            if self.conflict or self.sides.running[s] or not self.slots[s].tracked:
                self._kept[s] = False
            elif fitted:
                self._kept[s] = True
            elif not apart[s] or (chosen[s] >= 0 and m is None):
                self._kept[s] = False
