"""A stall restart tries the seed that last got the finger out first, and stops at the
first seed after which no stalled finger is stalled any more."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import require_menagerie
from test_retarget_fingertip import with_robot_tips

from handbridge.retarget import config_for
from handbridge.retarget.fingertip import FingertipRetargeter


def _open_hand() -> np.ndarray:
    """(21, 3) [m] a plausible open right hand in its hand frame."""
    kp = np.zeros((21, 3))
    bases = {1: (0.01, 0.03, 0.03), 5: (0, 0.026, 0.095), 9: (0, 0, 0.097)}
    bases |= {13: (0.01, -0.02, 0.09), 17: (0.017, -0.036, 0.075)}
    for i, b in bases.items():
        for j in range(4):
            kp[i + j] = np.array(b) + np.array([0.005 * j, 0, 0.022 * j])
    return kp


def qp_allegro() -> tuple[FingertipRetargeter, np.ndarray]:
    """An Allegro right hand on the QP path (no finger search, no speed limit, stall_step
    huge: every slow step a stall) and keypoints with the tips at its neutral pose's."""
    require_menagerie()
    cfg = config_for("allegro", "right")
    cfg = cfg.replace(
        ik=dataclasses.replace(cfg.ik, finger_search=False, stall_step=10.0, velocity_limit=None)
    )
    r = FingertipRetargeter(cfg)
    return r, with_robot_tips(r, _open_hand(), r.neutral)


@pytest.fixture()
def stalled() -> tuple[FingertipRetargeter, np.ndarray, list[np.ndarray]]:
    """`qp_allegro`, and a list that records where each restart seed's iterations start
    (the IK model's qpos)."""
    r, kp = qp_allegro()
    starts: list[np.ndarray] = []
    iterate = r._iterate

    def spy(n: int, teleop: bool) -> tuple[np.ndarray, float]:
        if not teleop:  # a restart seed's iterations
            starts.append(r.configuration.data.qpos.copy())
        return iterate(n, teleop)

    r._iterate = spy  # type: ignore[method-assign]
    return r, kp, starts


def _curl(r: FingertipRetargeter) -> None:
    """Warm start curled at the upper limits: every finger stalls toward neutral tips."""
    curled = r.guard.enforce(r.robot.limits[:, 1], r.neutral).q
    r._last_safe = curled
    r._after_safety(curled)
    r._cooldown = 0


def test_restart_stops_at_the_first_seed_that_gets_the_fingers_out(
    stalled: tuple[FingertipRetargeter, np.ndarray, list[np.ndarray]],
) -> None:
    """The neutral seed reaches the neutral tips: the other three seeds do not run (they
    cost as much each and could only refine what the next frames refine anyway)."""
    r, kp, starts = stalled
    _curl(r)
    cmd = r.retarget(kp)
    assert "restarted" in cmd.flags
    assert len(starts) == 1
    assert cmd.tip_errors.max() < 1e-3
    lo, hi = r.robot.limits.T
    assert np.all(cmd.q >= lo) and np.all(cmd.q <= hi)


def test_the_seed_that_won_last_goes_first(
    stalled: tuple[FingertipRetargeter, np.ndarray, list[np.ndarray]],
) -> None:
    """A finger whose last restart was won by the quarter-range seed starts its next
    restart from that seed; reaching within the stall error there, it tries no other, and
    the frames after refine it onto the target."""
    r, kp, starts = stalled
    seeds = r._seeds
    quarter = 2
    assert not np.allclose(seeds[quarter], seeds[0])
    _curl(r)
    r.retarget(kp)  # the neutral seed wins every finger
    starts.clear()
    r._seed_won[:] = quarter  # as if the quarter seed had got them out last time
    _curl(r)
    cmd = r.retarget(kp)
    assert "restarted" in cmd.flags
    chains = r._tip_chains.any(axis=0)  # every finger stalled: all their joints restart
    np.testing.assert_array_equal(starts[0][chains], seeds[quarter][chains])
    assert len(starts) == 1
    assert cmd.tip_errors.max() < r.config.ik.stall_error
    for _ in range(10):
        cmd = r.retarget(kp)
    assert cmd.tip_errors.max() < 1e-3
