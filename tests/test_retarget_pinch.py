"""Pinch preservation of the fingertip retargeter: pinches close, open hands stay open."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import RetargetConfigError
from handbridge.hand.joints import FINGERS, TIP_INDICES
from handbridge.retarget import build_retargeter, config_for
from handbridge.retarget.pinch import PinchFingertipRetargeter, finger_gaps, tip_radius
from handbridge.retarget.pinch_poses import PAD_GAP, pinch_approach
from handbridge.retarget.settings import PinchSettings


def _human(kp: np.ndarray, finger: str) -> np.ndarray:
    return np.asarray(np.linalg.norm(kp[:, 4] - kp[:, TIP_INDICES[FINGERS.index(finger)]], axis=1))


def test_pinch_approach_is_exact() -> None:
    for finger in ("index", "middle"):
        kp = pinch_approach(finger)
        d = _human(kp, finger)
        assert d[0] > 0.07  # open
        assert abs(d[-1] - PAD_GAP) < 5e-4  # pads touching


@pytest.mark.parametrize("robot", ["allegro", "shadow", "leap"])
@pytest.mark.parametrize("finger", ["index", "middle"])
def test_pinches_close_without_penetration(robot: str, finger: str) -> None:
    require_menagerie()
    config = config_for(robot)
    kp = pinch_approach(finger)
    pinch = _human(kp, finger) < config.pinch.enter
    gaps = {}
    for enabled in (False, True):
        cfg = config.replace(pinch=PinchSettings(enabled=enabled))
        retargeter = build_retargeter(cfg)
        commands = retargeter.retarget_sequence(kp)
        q = np.array([c.q for c in commands])
        gaps[enabled] = finger_gaps(retargeter.robot, cfg, q, finger)
        assert max(c.penetration for c in commands) <= cfg.safety.penetration_tolerance
        lo, hi = retargeter.robot.limits.T
        assert np.all((q >= lo - 1e-9) & (q <= hi + 1e-9))
    assert np.median(gaps[True][pinch]) <= 0.005  # the pinch closes
    assert gaps[True][pinch].min() > 0.0  # without the distal links penetrating
    assert np.median(gaps[True][pinch]) < np.median(gaps[False][pinch])
    # before the pair pinches the output is the ordinary one (an open hand stays open)
    first = int(np.argmax(pinch))
    np.testing.assert_allclose(gaps[True][:first], gaps[False][:first], atol=1e-9)


def test_open_after_pinch_opens_again() -> None:
    require_menagerie()
    config = config_for("allegro")
    kp = pinch_approach("index")
    there_and_back = np.concatenate([kp, kp[::-1], np.repeat(kp[:1], 10, axis=0)])
    out = {}
    for enabled in (False, True):
        cfg = config.replace(pinch=PinchSettings(enabled=enabled))
        retargeter = build_retargeter(cfg)
        q = np.array([c.q for c in retargeter.retarget_sequence(there_and_back)])
        out[enabled] = finger_gaps(retargeter.robot, cfg, q[-1:], "index")[0]
    assert out[True] > 0.02  # open again
    assert abs(out[True] - out[False]) < 0.002


def test_hysteresis() -> None:
    require_menagerie()
    retargeter = build_retargeter(config_for("allegro"))
    assert isinstance(retargeter, PinchFingertipRetargeter)
    kp = pinch_approach("index", frames=2, hold=0)[0].copy()
    thumb = kp[4].copy()
    index = retargeter.pair_fingers.index("index")
    states = []
    for d in (0.025, 0.019, 0.025, 0.029, 0.031, 0.025):
        frame = kp.copy()
        direction = (kp[8] - thumb) / np.linalg.norm(kp[8] - thumb)
        frame[8] = thumb + d * direction
        retargeter.retarget(frame)
        states.append(bool(retargeter.active[index]))
    assert states == [False, True, True, True, False, False]


def test_tip_radius_of_allegro_capsule() -> None:
    require_menagerie()
    config = config_for("allegro")
    robot = config.build_robot()
    # the tip capsule's radius is 12 mm and the site sits at its end cap's centre
    assert tip_radius(robot, "ff_tip_site") == pytest.approx(0.012, abs=5e-4)


def test_pinch_settings_are_checked() -> None:
    with pytest.raises(RetargetConfigError, match=r"pinch.exit \(0.01\) must exceed"):
        PinchSettings(enter=0.02, exit=0.01)


def test_pinch_on_a_derived_urdf_config() -> None:
    from conftest import shared_path

    from handbridge.retarget.catalog import resolve_config

    urdf = shared_path("peers", "dex-urdf", "allegro_hand", "allegro_hand_right.urdf")
    config = resolve_config(str(urdf))
    retargeter = build_retargeter(config)
    kp = pinch_approach("index")
    commands = retargeter.retarget_sequence(kp)
    q = np.array([c.q for c in commands])
    pinch = _human(kp, "index") < config.pinch.enter
    gaps = finger_gaps(retargeter.robot, config, q, "index")
    assert np.median(gaps[pinch]) <= 0.005
    assert max(c.penetration for c in commands) <= config.safety.penetration_tolerance
