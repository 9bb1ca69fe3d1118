"""The safety guard: limits, back-off from self-penetration, never a snap to neutral."""

from __future__ import annotations

from functools import cache

import numpy as np
from conftest import require_menagerie

from handbridge.retarget import build_retargeter, config_for
from handbridge.retarget.safety import SafetyGuard

FINGERS_FLEX = [1, 2, 3, 5, 6, 7, 9, 10, 11]
"""Allegro flexion joints of the index, middle and ring fingers (not the thumb)."""

THUMB = slice(12, 16)
"""Allegro thumb joints."""


@cache
def _guard() -> SafetyGuard:
    require_menagerie()
    return build_retargeter(config_for("allegro", "right")).guard


def _grasp_with_thumb_in_palm() -> tuple[np.ndarray, np.ndarray]:
    """An Allegro grasp: fingers half flexed, thumb curled to its limits (into the palm,
    about 22 mm deep), and the same grasp with the thumb at its neutral pose (safe)."""
    guard = _guard()
    up = guard.upper
    grasp = guard.neutral.copy()
    grasp[FINGERS_FLEX] = 0.5 * up[FINGERS_FLEX]
    unsafe = grasp.copy()
    unsafe[THUMB] = up[THUMB]
    return unsafe, grasp


def test_unsafe_last_command_does_not_snap_to_neutral() -> None:
    """The command it backs off toward penetrates (the thumb in the palm): the old guard
    returned the open neutral pose; now the fingers keep their grasp and their new
    targets, and only the thumb backs off, to within the tolerance."""
    guard = _guard()
    tol = guard.settings.penetration_tolerance
    unsafe, grasp = _grasp_with_thumb_in_palm()
    assert guard.penetration(unsafe) > 10 * tol
    assert guard.penetration(grasp) == 0.0
    q = unsafe.copy()
    q[2] += 0.1  # the index finger closes a little further this frame
    out = guard.enforce(q, unsafe)
    assert out.backoff
    assert out.penetration <= tol
    assert guard.penetration(out.q) <= tol
    assert guard.within_limits(out.q)
    np.testing.assert_array_equal(out.q[FINGERS_FLEX], q[FINGERS_FLEX])
    assert np.linalg.norm(out.q - guard.neutral) > 1.0  # not snapped open
    # The thumb stays as far into its curl as the tolerance lets it, beyond the grasp's.
    assert np.all(out.q[THUMB] >= grasp[THUMB] - 1e-12)
    assert out.q[THUMB].sum() > grasp[THUMB].sum() + 0.5


def test_safe_anchor_is_nearest_safe_pose_toward_neutral() -> None:
    guard = _guard()
    tol = guard.settings.penetration_tolerance
    unsafe, grasp = _grasp_with_thumb_in_palm()
    anchor = guard.safe_anchor(unsafe)
    assert guard.penetration(anchor) <= tol
    np.testing.assert_array_equal(anchor[FINGERS_FLEX], unsafe[FINGERS_FLEX])
    # Safe commands come back unchanged (clipped into the limits only).
    np.testing.assert_array_equal(guard.safe_anchor(grasp), grasp)
    high = grasp.copy()
    high[0] = guard.upper[0] + 1.0
    assert guard.safe_anchor(high)[0] == guard.upper[0]


def test_backoff_toward_safe_command_keeps_other_fingers() -> None:
    """A safe last command: the penetrating finger backs off toward it; the others keep
    their new targets; out of the limits is clipped and said."""
    guard = _guard()
    tol = guard.settings.penetration_tolerance
    unsafe, grasp = _grasp_with_thumb_in_palm()
    q = unsafe.copy()
    q[5] = guard.upper[5] + 0.5
    out = guard.enforce(q, grasp)
    assert out.clipped and out.backoff
    assert guard.penetration(out.q) <= tol
    assert guard.within_limits(out.q)
    assert out.q[5] == guard.upper[5]
    assert 0.0 < out.alpha < 1.0
    np.testing.assert_allclose(
        out.q[THUMB], grasp[THUMB] + out.alpha * (unsafe[THUMB] - grasp[THUMB])
    )
    free = guard.enforce(grasp, grasp)
    assert not free.backoff and free.alpha == 1.0
