"""A finger whose stall restart found nothing waits `RESTART_HOLD` frames before its next,
even where its target has moved on (a target out of reach moves and stalls again)."""

from __future__ import annotations

import numpy as np
from test_retarget_restart_seeds import qp_allegro

from handbridge.hand.joints import BASE_INDICES, FINGERS
from handbridge.retarget.fingertip import RESTART_HOLD, RESTART_MOVE, FingertipRetargeter


def _far_index() -> tuple[FingertipRetargeter, np.ndarray, int]:
    """`qp_allegro` with the index tip far out of reach, and that tip's keypoint row."""
    r, kp = qp_allegro()
    row = BASE_INDICES[FINGERS.index("index")] + 3
    kp[row] += (0.0, 0.0, 0.12)
    return r, kp, row


def _restarts(r: FingertipRetargeter, kp: np.ndarray) -> tuple[int, tuple[str, ...]]:
    """Restarts run by one frame with the cooldown spent, and the frame's flags."""
    r._cooldown = 0
    runs = r.restarts
    cmd = r.retarget(kp)
    return r.restarts - runs, cmd.flags


def test_a_finger_whose_restart_found_nothing_waits() -> None:
    r, kp, row = _far_index()
    for _ in range(6):  # until a restart finds nothing better than where the finger is
        ran, flags = _restarts(r, kp)
        if ran and "stalled" in flags:
            break
    else:
        raise AssertionError("no restart came up empty on an unreachable tip")
    assert r.config.ik.restart_iterations > 0
    step = np.array([0.0, 1.5 * RESTART_MOVE, 0.0])
    kp[row] += step  # moved on: RESTART_MOVE alone would allow a restart now
    ran, _ = _restarts(r, kp)
    assert ran == 0
    runs = r.restarts
    for _ in range(RESTART_HOLD - 2):  # the frames after, but for the hold's last
        r._cooldown = 0
        r.retarget(kp)
    assert r.restarts == runs
    kp[row] += step
    ran, _ = _restarts(r, kp)
    assert ran == 1  # the hold is over
    lo, hi = r.robot.limits.T
    cmd = r.retarget(kp)
    assert np.all(cmd.q >= lo) and np.all(cmd.q <= hi)
