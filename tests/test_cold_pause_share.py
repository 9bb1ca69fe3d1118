"""`ColdPause`'s second reason to wait: a lost hand's cold steps that missed on its share
of a blob merged with the other hand, beside that hand's accepted fit (``share_misses``,
`BimanualConfig.share_misses`; end to end on crossing seed 74: `test_bimanual_share_wait`).
A refactor with the same outputs (the count lived in `BimanualTracker` before), so
these fail on the old code only for want of the API."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.vision.cold_pause import ColdPause

HERE = np.array([0.0, 0.0, 0.5])


def _missed(pause: ColdPause, s: int, steps: int, share: bool = True, beside: bool = True) -> None:
    for _ in range(steps):
        assert not pause.waits(s, True, HERE, share, beside)
        pause.measured(s, False, True, share, beside)


def test_two_misses_on_a_share_beside_a_fit_wait_while_it_stays_so() -> None:
    pause = ColdPause(share_misses=2)
    _missed(pause, 0, 2)
    assert pause.waits(0, True, HERE, True, True)
    assert pause.waits(0, True, HERE, True, True)
    assert not pause.waits(0, False, HERE, True, True)  # not due: nothing to wait for
    assert not pause.waits(0, True, HERE, True, False)  # the other hand's fit is gone
    assert not pause.waits(1, True, HERE, True, True)  # the other slot counts its own
    assert pause.share_skipped == [2, 0] and pause.skipped == [0, 0]


def test_own_blobs_a_fit_or_a_new_track_start_the_count_over() -> None:
    pause = ColdPause(share_misses=2)
    _missed(pause, 0, 2)
    assert not pause.waits(0, True, HERE, False, True)  # its blobs its own again
    assert not pause.waits(0, True, HERE, True, True)
    _missed(pause, 0, 1)
    pause.measured(0, True, False, True, True)  # an accepted (warm) fit
    _missed(pause, 0, 1)
    assert not pause.waits(0, True, HERE, True, True)
    _missed(pause, 0, 1)
    pause.clear(0)  # a new track
    assert not pause.waits(0, True, HERE, True, True)
    _missed(pause, 0, 1, beside=False)  # a miss beside no fit starts over too
    _missed(pause, 0, 1)
    assert not pause.waits(0, True, HERE, True, True)


def test_zero_never_waits_and_a_negative_count_is_named() -> None:
    pause = ColdPause(share_misses=0)
    _missed(pause, 0, 5)
    assert not pause.waits(0, True, HERE, True, True)
    with pytest.raises(ConfigError, match="share_misses"):
        ColdPause(share_misses=-1)
