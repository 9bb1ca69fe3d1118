"""The robot pair shares its stall restarts: at most one hand restarts per frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import require_menagerie
from test_retarget_fingertip import with_robot_tips
from test_retarget_restart_seeds import _open_hand

from handbridge.retarget.fingertip import FingertipRetargeter
from handbridge.retarget.pair import MIRROR, PairRetargeter, pair_configs


def _stalled(r: FingertipRetargeter, hand: np.ndarray) -> np.ndarray:
    """Curl ``r`` at its upper limits and return keypoints whose tips are the neutral
    pose's: every finger stalls at its limits (stall_step is huge in these configs), and
    only a restart (from neutral) reaches the targets."""
    kp = with_robot_tips(r, hand, r.neutral)
    curled = r.guard.enforce(r.robot.limits[:, 1], r.neutral).q
    r._last_safe = curled
    r._after_safety(curled)
    return kp


@pytest.fixture()
def stalled_pair() -> tuple[PairRetargeter, list[np.ndarray]]:
    """An Allegro pair on the QP path (no finger search, no speed limit), both hands
    curled and stalled toward targets at their neutral tips."""
    require_menagerie()
    configs = [
        c.replace(
            ik=dataclasses.replace(c.ik, finger_search=False, stall_step=10.0, velocity_limit=None)
        )
        for c in pair_configs("allegro")
    ]
    pair = PairRetargeter(configs)
    hands = [_open_hand() @ MIRROR, _open_hand()]
    kps = []
    for r, hand in zip(pair.retargeters, hands, strict=True):
        assert isinstance(r, FingertipRetargeter) and r._search is None
        kps.append(_stalled(r, hand))
    return pair, kps


def test_two_stalled_hands_restart_on_consecutive_frames(
    stalled_pair: tuple[PairRetargeter, list[np.ndarray]],
) -> None:
    """Both hands stall on the same frame: the left restarts (and reaches its targets),
    the right keeps its constrained-QP result and, stalled still, restarts on the next
    frame."""
    pair, kps = stalled_pair
    first = pair.solve(kps, None, 0)
    assert "restarted" in first[0].flags and first[0].tip_errors.max() < 1e-3
    assert "restarted" not in first[1].flags and first[1].tip_errors.max() > 0.01
    _stalled(pair.retargeters[1], _open_hand())  # the right hand stalls still
    second = pair.solve(kps, None, 1)
    assert "restarted" in second[1].flags and second[1].tip_errors.max() < 1e-3
    assert "restarted" not in second[0].flags
    for cmds in (first, second):
        for r, c in zip(pair.retargeters, cmds, strict=True):
            lo, hi = r.robot.limits.T
            assert np.all(c.q >= lo) and np.all(c.q <= hi)


def test_the_hand_that_waited_goes_first(
    stalled_pair: tuple[PairRetargeter, list[np.ndarray]],
) -> None:
    """After the right hand waited a frame it has the restart on the next one, even when
    the left stalls again then (its cooldown over): the left waits instead, and restarts
    on the frame after."""
    pair, kps = stalled_pair
    left, right = pair.retargeters
    assert isinstance(left, FingertipRetargeter) and isinstance(right, FingertipRetargeter)

    def restarted() -> list[bool]:
        return ["restarted" in c.flags for c in pair.solve(kps, None, 0)]

    assert restarted() == [True, False]
    assert (left.restarts, left.deferred, right.restarts, right.deferred) == (1, 0, 0, 1)
    for r, hand in ((left, _open_hand() @ MIRROR), (right, _open_hand())):
        _stalled(r, hand)
    left._cooldown = 0  # as if 30 frames had passed
    assert restarted() == [False, True]
    assert (left.restarts, left.deferred, right.restarts, right.deferred) == (1, 1, 1, 1)
    _stalled(left, _open_hand() @ MIRROR)
    assert restarted() == [True, False]
    assert (left.restarts, right.restarts) == (2, 1)
