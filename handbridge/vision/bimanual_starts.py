"""Where a two-hand tracker's tracks start and end (`StartsMixin` of `BimanualTracker`).

A free slot's new hand is picked among the blob pairs no tracked hand took: of one hand's
extent and size, beyond every tracked hand's gate and ``start_clearance``, within the best
pairing of the free blobs into two hands; two appearing together, or one beside a young
track, take their slots by their places (`hand_assignment.sides_by_layout`). A slot measured
``barren_frames`` frames in a row without a hand on a pair too small for one is dropped. A
hand found again keeps its slot's id.
"""

from __future__ import annotations

import numpy as np

from handbridge.vision.bimanual_sides import SidesMixin
from handbridge.vision.blob_split import ViewHands
from handbridge.vision.hand_assignment import (
    Candidate,
    blob_size,
    new_hands,
    one_hand_extent,
    sides_by_layout,
)


class StartsMixin(SidesMixin):
    """New tracks and dropped pairs of `BimanualTracker` (its state, declared here and
    in `SidesMixin`; a young track's side corrected by its place swaps the slots)."""

    _focal: float
    _middle: float
    _next_id: int

    def _new_hands(
        self,
        views: list[ViewHands],
        cands: list[Candidate],
        chosen: list[int],
        free_slots: list[int],
        t: float,
    ) -> tuple[list[int], list[bool]]:
        """The free slots' new hands among the candidates left (`new_hands`), each
        beyond every tracked hand's gate and ``start_clearance`` (a held hand seen again
        is not a new one), with blobs of one hand's extent (`one_hand_extent`) and
        size (`blob_size`);
        two appearing together, or one beside a hand tracked for at most
        ``side_window`` s, take their slots by their places (`sides_by_layout`)."""
        acfg = self.config.assignment
        tracked = [self.slots[s] for s in (0, 1) if self.slots[s].tracked]
        taken = [k for k in chosen if k >= 0]
        used_l = {cands[k].left for k in taken}
        used_r = {cands[k].right for k in taken}
        length = max(float(tr.model.hand_length) for tr in self.trackers)

        def one_hand(c: Candidate) -> bool:
            # free blobs of one hand's extent, not too small for a hand at their depth
            bl, br = views[0].blobs[c.left], views[1].blobs[c.right]
            return (
                c.left not in used_l
                and c.right not in used_r
                and one_hand_extent(bl, br, c.centre[2], self._focal, length) <= acfg.start_extent
                and blob_size(bl, br, c.centre[2], self._focal) >= acfg.start_size
            )

        allowed = [
            k
            for k, c in enumerate(cands)
            if one_hand(c)
            and all(
                np.linalg.norm(c.centre - s.predict(t)) > max(s.gate(t, acfg), acfg.start_clearance)
                for s in tracked
            )
        ]
        if len(free_slots) == 1 and len(allowed) > 1:
            # the new hand's blob pair is one of the best pairing of all free blobs into
            # two hands (a pair across the two hands, nearer than either, leaves the
            # other two blobs unpaired: it is never a hand)
            unused = [k for k, c in enumerate(cands) if one_hand(c)]
            matching = new_hands(
                [cands[k] for k in unused],
                (),
                2,
                2.0 * self.config.tracker.min_hand_area,
                acfg.start_ratio,
                acfg.start_apart,
            )
            if len(matching) == 2:
                best = {unused[i] for i in matching}
                allowed = [k for k in allowed if k in best]
        sub = new_hands(
            [cands[k] for k in allowed],
            (),
            len(free_slots),
            2.0 * self.config.tracker.min_hand_area,
            acfg.start_ratio,
            acfg.start_apart,
        )
        picks = [allowed[i] for i in sub]
        new = [False, False]
        if not picks:
            return chosen, new
        if len(free_slots) == 2:
            order = sides_by_layout([cands[k].centre for k in picks], acfg.layout, self._middle)
            for k, s in zip(picks, order, strict=True):
                chosen[s], new[s] = k, True
            return chosen, new
        free, held = free_slots[0], 1 - free_slots[0]
        other = self.slots[held]
        if t - other.started <= self.config.side_window and chosen[held] >= 0:
            # a young track's side came from its place alone: the pair decides
            pair = [cands[chosen[held]].centre, cands[picks[0]].centre]
            if sides_by_layout(pair, acfg.layout)[0] != held:
                self._swap_slots()
                chosen = [chosen[1], chosen[0]]
                free, held = held, free
        chosen[free], new[free] = picks[0], True
        return chosen, new

    def _barren_pair(self, s: int, views: list[ViewHands], c: Candidate) -> bool:
        """Whether slot ``s``, measured ``barren_frames`` frames in a row on its blobs
        without its tracker finding a hand there, is assigned a blob pair too small for a
        hand at the depth it triangulates to (``start_size``: no track would start on
        it): then it is not this hand's (a pairing across the two hands, or of two
        fragments), and its track is dropped (the slot keeps its id)."""
        n = self.config.barren_frames
        if n <= 0 or self._barren[s] < n:
            return False
        bl, br = views[0].blobs[c.left], views[1].blobs[c.right]
        size = blob_size(bl, br, c.centre[2], self._focal)
        return bool(size < self.config.assignment.start_size)

    def _track_id(self, s: int) -> int:
        """The id of slot ``s``'s new track: the id its hand had before (a hand lost
        and found again keeps its identity), else a fresh one."""
        if self._last_ids[s] < 0:
            self._last_ids[s] = self._next_id
            self._next_id += 1
        return self._last_ids[s]
