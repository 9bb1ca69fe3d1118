"""Pinch retargeting onto the Robotiq 2F-85."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import RetargetConfigError
from handbridge.retarget import GripperRetargeter, build_retargeter, config_for


@pytest.fixture(scope="module")
def gripper() -> GripperRetargeter:
    require_menagerie()
    r = build_retargeter(config_for("robotiq_2f85"))
    assert isinstance(r, GripperRetargeter)
    return r


def _pinch(aperture: float) -> np.ndarray:
    kp = np.zeros((21, 3))
    kp[1:] = np.linspace([0, 0.02, 0.05], [0.04, -0.04, 0.15], 20)
    kp[4] = [0.03, 0.0, 0.12]
    kp[8] = kp[4] + [0, aperture, 0]
    return kp


def test_round_trip_opening(gripper: GripperRetargeter, rng: np.random.Generator) -> None:
    """Random opening -> the human aperture that asks for it -> retarget -> within 2 mm."""
    s = gripper.settings
    lo, hi = gripper.opening_range
    assert hi - lo > 0.07  # the 2F-85 opens ~85 mm
    for gap in rng.uniform(lo, hi, 6):
        aperture = s.closed_aperture + (gap - lo) / (hi - lo) * (
            s.open_aperture - s.closed_aperture
        )
        cmd = gripper.retarget(_pinch(aperture))
        actual = gripper.table.gap_of(cmd.q, gripper._data)
        assert abs(actual - gap) < 2e-3
        assert cmd.success and cmd.tip_errors[0] < 2e-3
        lo_q, hi_q = gripper.robot.limits.T
        assert np.all((cmd.q >= lo_q) & (cmd.q <= hi_q))


def test_extremes_and_monotonic(gripper: GripperRetargeter) -> None:
    closed = gripper.retarget(_pinch(0.0))
    wide = gripper.retarget(_pinch(0.3))
    g = gripper.table.gap_of
    assert g(closed.q, gripper._data) < g(wide.q, gripper._data)
    assert closed.position("right_driver_joint") > wide.position("right_driver_joint")
    assert np.all(np.diff(gripper.table.gap) >= 0)


def test_wrong_methods() -> None:
    require_menagerie()
    with pytest.raises(RetargetConfigError, match=r"method 'fingertip' does not apply.*'gripper'"):
        build_retargeter(config_for("robotiq_2f85"), "fingertip")
    with pytest.raises(RetargetConfigError, match=r"method 'gripper' does not apply"):
        build_retargeter(config_for("allegro"), "gripper")
    with pytest.raises(RetargetConfigError, match=r"unknown retarget method 'dexpilot'"):
        build_retargeter(config_for("allegro"), "dexpilot")  # type: ignore[arg-type]
