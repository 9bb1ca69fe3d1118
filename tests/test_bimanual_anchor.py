"""A hand's anchor (its blobs' centre from its fitted wrist) learnt wrong
(`BimanualTracker._off`, ``anchor_reach``): learnt from a candidate triangulated too near
(handover 61, frames 18-20: 11-13 cm), it rejected every right fit of the hand once its
blobs were triangulated right again; an accepted fit on blobs of this hand alone, near
its prediction, now keeps the fit and the anchor is relearnt from it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_bimanual import RIG

from handbridge.errors import ConfigError
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.hand_assignment import Candidate
from handbridge.vision.observation import HandObservation

WRIST = np.array([0.0, -0.064, 0.572])  # the fitted wrist (truth 0.003, -0.064, 0.573)
BLOBS = np.array([-0.005, 0.0, 0.586])  # its blobs' centre, triangulated right
STALE = np.array([0.023, 0.07, -0.133])  # the anchor learnt from a candidate 13 cm near


def _tracker(config: BimanualConfig) -> BimanualTracker:
    """The right slot tracked at its blobs 0.1 s ago, its anchor the stale one."""
    tracker = BimanualTracker(RIG, config)
    slot = tracker.slots[1]
    slot.start(1, BLOBS, 0.0)
    slot.anchor = STALE.copy()
    return tracker


def _fit(flags: tuple[str, ...]) -> HandObservation:
    """A measured hand with its wrist at `WRIST`."""
    pose = np.eye(4)
    pose[:3, 3] = WRIST
    held = HandObservation.no_hand(3, 0.1, "right", flags)
    return replace(held, has_hand=True, track_id=1, palm_pose=pose)


CAND = Candidate(0, 0, BLOBS, 0.5, 4000.0)


def test_an_accepted_fit_on_its_own_blobs_is_kept_despite_a_stale_anchor() -> None:
    tracker = _tracker(BimanualConfig())
    assert not tracker._off(1, _fit(("model_fitted",)), CAND, False, 0.1, True)


def test_the_anchor_still_rejects_unaccepted_shared_far_or_disabled() -> None:
    tracker = _tracker(BimanualConfig())
    # a palm the model fit did not confirm, or blobs shared with the other hand
    assert tracker._off(1, _fit(("predicted",)), CAND, False, 0.1, True)
    assert tracker._off(1, _fit(("model_fitted",)), CAND, False, 0.1, False)
    # blobs far from the track's prediction are not surely this hand's
    moved = _tracker(BimanualConfig())
    moved.slots[1].start(1, BLOBS + np.array([0.15, 0.0, 0.0]), 0.0)
    moved.slots[1].anchor = STALE.copy()
    assert moved._off(1, _fit(("model_fitted",)), CAND, False, 0.1, True)
    # a wrist further from its blobs than anchor_reach hand lengths
    near = _tracker(BimanualConfig(anchor_reach=0.3))
    assert near._off(1, _fit(("model_fitted",)), CAND, False, 0.1, True)
    off = _tracker(BimanualConfig(anchor_reach=0.0))
    assert off._off(1, _fit(("model_fitted",)), CAND, False, 0.1, True)
    with pytest.raises(ConfigError, match="anchor_reach"):
        BimanualConfig(anchor_reach=-0.1)
