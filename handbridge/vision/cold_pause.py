"""A lost hand's cold search waits while its blobs stay as they were when it missed by far
(`ColdPause`), or missed twice on the same pixels.

A hand whose model fit has no recent fit to start from runs a cold search step each frame
(`fit_driver.FitDriver.cold_step`: dozens of starts screened, a few refined; 40-80 ms on
a 2-core machine, against a warm fit's 5-10 ms). With two hands in view a hand is often
lost on blobs that do not show it as one hand: merged with the other hand's, or cut by
it, where every start misses the silhouettes by pixels. On the tuning renders (seeds
27-34, 273 cold steps) no step whose best fit missed by 3 px or more was followed by an
accepted cold fit on the same blobs within 8 frames; each accepted one came after the
hand's blobs moved (the hands parting, the blob pair changing). So after a step that
misses by ``miss_px`` the hand's search waits until its blob pair's centre has moved
``moved`` from where that step ran, or for ``frames`` frames at most; a nearer miss or an
accepted fit never waits. The search resumes where it was (a frame it waits runs no step
and counts none of its rounds). A side test's spare (`side_test`, the other side's
model) has a pause of its own, on its own misses: the own model's far miss does not
hold it (a hand of the other side misses the own model by far), the spare's does (on
the tuning renders, seeds 31-33, no spare cold step after its own far miss on blobs
that stayed put was accepted).

A second miss from ``near_px`` (2 px: it seeds no next fit) to ``miss_px`` on the same
pixels as the slot's previous one (the blob pair's centre within ``still``, its summed
area within ``still_area``: a hand that keeps still in the images, merged with or cut
by the other's) counts as a far miss. On the tuning renders (seeds 11-13, 41-43, 51-53,
61-66, 71-73, handover and crossing, 40 frames) this took 583 cold steps to 572 (handover
71: 34 -> 27) with no hand found on fewer frames. Pausing after any miss on unchanged
blobs lost found frames (handover 64, right hand 11 -> 2 of 40; handover 43, left 32 ->
26): a skipped step changes which starts the search tries later.

One more reason to wait (``share_misses``, `BimanualConfig.share_misses`): a lost hand
whose last cold steps missed on its share of a blob merged with the other hand (its
blobs not its own in both views), beside that hand's accepted fit, waits while it
stays on such a share beside that fit; blobs of its own again, a new track or an
accepted fit start the count over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handbridge.errors import ConfigError


@dataclass(frozen=True)
class ColdPauseConfig:
    """When a lost hand's cold search waits (`ColdPause`)."""

    miss_px: float = 3.0
    """[px] a cold step whose best fit's rms is at least this (far past the 0.5 px that
    accepts and the 2 px that seeds the next fit) waits for the blobs to change
    (inf: never)."""
    moved: float = 0.02
    """[m] the hand's blob pair's triangulated centre moved this far from where the far
    miss ran: the search resumes."""
    frames: int = 15
    """[frames] the search resumes after waiting this many frames at most."""
    near_px: float = 2.0
    """[px] a cold step whose best fit's rms is at least this (it seeds no next fit:
    ``seed_rms_px``), on the same blobs as the slot's previous such step, counts as a
    far miss (inf: never)."""
    still: float = 0.003
    """[m] the same blobs: their triangulated centre within this of the previous
    step's."""
    still_area: float = 0.03
    """The same blobs: their summed area [px^2] within this fraction of the previous
    step's."""

    def __post_init__(self) -> None:
        if not self.miss_px > 0.0:
            raise ConfigError(f"cold pause miss_px must be > 0 [px], got {self.miss_px}")
        if not self.moved >= 0.0:
            raise ConfigError(f"cold pause moved must be >= 0 [m], got {self.moved}")
        if self.frames < 0:
            raise ConfigError(f"cold pause frames must be >= 0, got {self.frames}")
        if not self.near_px > 0.0:
            raise ConfigError(f"cold pause near_px must be > 0 [px], got {self.near_px}")
        if not self.still >= 0.0:
            raise ConfigError(f"cold pause still must be >= 0 [m], got {self.still}")
        if not self.still_area >= 0.0:
            raise ConfigError(f"cold pause still_area must be >= 0, got {self.still_area}")


class ColdPause:
    """Per hand slot (0 left, 1 right), whether its cold search waits this frame.

    Args:
        config: settings.
        share_misses: [steps] a slot whose last this many cold steps missed on a share
            of a merged blob beside the other hand's accepted fit waits while it stays
            so (0: never).
    """

    def __init__(self, config: ColdPauseConfig | None = None, share_misses: int = 0) -> None:
        if share_misses < 0:
            raise ConfigError(f"share_misses must be >= 0 [steps], got {share_misses}")
        self.config = config or ColdPauseConfig()
        self.share_misses = share_misses
        # each slot's far miss: the blob centre [m] it ran at, and the frames waited since
        self._at: list[np.ndarray | None] = [None, None]
        # each slot's last miss from near_px: its blobs' centre [m] and summed area
        # [px^2] (kept over a new track on them: the same pixels, the same evidence)
        self._last: list[tuple[np.ndarray, float] | None] = [None, None]
        self._waited = [0, 0]
        self.skipped = [0, 0]  # cold steps not run after a far miss, per slot (all tracks)
        # each slot's cold steps missed in a row on shares beside the other's fit
        self._shares = [0, 0]
        self.share_skipped = [0, 0]  # cold steps not run on such shares, per slot

    def waits(
        self, s: int, due: bool, centre: np.ndarray, share: bool = False, beside: bool = False
    ) -> bool:
        """Whether slot ``s``'s cold step, ``due`` this frame on blobs centred at
        ``centre`` (3,) [m], waits (counted): after a far miss while its blobs stay put
        (not when the pause ends this frame: its blobs moved, or it waited long
        enough), or on ``share`` (its blobs a share of a blob merged with the other
        hand) ``beside`` the other hand's fit accepted on its last frame, once its last
        ``share_misses`` steps missed there (`measured`). Blobs of its own (``share``
        False) start the share's count over."""
        if not share:
            self._shares[s] = 0
        if self._far_waits(s, due, centre):
            return True
        k = self.share_misses
        if due and share and beside and 0 < k <= self._shares[s]:
            self.share_skipped[s] += 1
            return True
        return False

    def _far_waits(self, s: int, due: bool, centre: np.ndarray) -> bool:
        """Whether slot ``s``'s due cold step waits after a far miss (`waits`)."""
        at = self._at[s]
        if not due or at is None:
            return False
        cfg = self.config
        moved = float(np.linalg.norm(np.asarray(centre, dtype=np.float64) - at))
        if not moved < cfg.moved or self._waited[s] >= cfg.frames:
            self._end(s)
            return False
        self._waited[s] += 1
        self.skipped[s] += 1
        return True

    def ran(
        self,
        s: int,
        rms: float | None,
        centre: np.ndarray,
        area: float | None = None,
    ) -> None:
        """Slot ``s`` ran a cold step on blobs centred at ``centre`` (3,) [m] of summed
        ``area`` [px^2] whose best fit's rms was ``rms`` [px] (None: no fit came of
        it): a far miss pauses its search, and so does a miss from ``near_px`` on the
        same blobs as the slot's previous one (``area`` given); anything else ends a
        pause."""
        cfg = self.config
        here = np.array(centre, dtype=np.float64)
        last, self._last[s] = self._last[s], None
        same = False
        if last is not None and area is not None:
            moved = float(np.linalg.norm(here - last[0]))
            same = moved <= cfg.still and abs(float(area) - last[1]) <= cfg.still_area * last[1]
        if rms is not None and (rms >= cfg.miss_px or (rms >= cfg.near_px and same)):
            self._at[s] = here
            self._waited[s] = 0
        else:
            self._end(s)
            if rms is not None and rms >= cfg.near_px and area is not None:
                self._last[s] = (here, float(area))

    def measured(self, s: int, fitted: bool, stepped: bool, share: bool, beside: bool) -> None:
        """Slot ``s`` was measured this frame: its fit accepted (``fitted``), or a cold
        step run (``stepped``) on ``share`` (`waits`) ``beside`` the other hand's
        accepted fit: a miss there counts toward ``share_misses``; an accepted fit, or
        a cold step on its own blobs or beside no fit, starts the count over."""
        if fitted:
            self._shares[s] = 0
        elif stepped:
            self._shares[s] = self._shares[s] + 1 if share and beside else 0

    def clear(self, s: int) -> None:
        """Slot ``s``'s search does not wait (a new track, its track ended, a fit):
        neither a far miss's pause nor a share's count holds."""
        self._end(s)
        self._shares[s] = 0

    def _end(self, s: int) -> None:
        """Slot ``s``'s pause after a far miss ends."""
        self._at[s] = None
        self._waited[s] = 0

    def paused(self, s: int) -> bool:
        """Whether slot ``s``'s search is paused after a far miss."""
        return self._at[s] is not None


__all__ = ["ColdPause", "ColdPauseConfig"]
