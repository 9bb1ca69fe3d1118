"""Joint-space retargeting: angles measured from keypoints, the map, clamping."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.hand.joints import JOINT_NAMES
from handbridge.retarget import build_retargeter, config_for, human_joint_angles


def _rot(axis: np.ndarray, a: float) -> np.ndarray:
    """Rotation by ``a`` [rad] about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def _hand(flex: float = 0.0, pip: float = 0.0) -> np.ndarray:
    """A flat right hand, each finger straight along its metacarpal (wrist -> MCP, in the
    palm plane x = 0); the index finger bent by ``flex`` at the MCP and ``pip`` at the PIP
    about its lateral axis (metacarpal direction x palm normal)."""
    kp = np.zeros((21, 3))
    for f, y in zip(range(5), (0.03, 0.025, 0.0, -0.02, -0.035), strict=True):
        base = np.array([0.0, y, 0.09 if f else 0.03])
        direction = base / np.linalg.norm(base)
        for j in range(4):
            kp[1 + 4 * f + j] = base + 0.025 * j * direction
    ref = kp[5] / np.linalg.norm(kp[5])
    lateral = np.cross(ref, [1.0, 0.0, 0.0])
    b = 0.025 * ref
    p = kp[5] + _rot(lateral, flex) @ b
    d = p + _rot(lateral, flex + pip) @ b
    kp[6], kp[7], kp[8] = p, d, d + _rot(lateral, flex + pip) @ b
    return kp


def test_flat_hand_has_zero_finger_angles() -> None:
    a = human_joint_angles(_hand())
    assert a.shape == (20,)
    np.testing.assert_allclose(a[4:], 0.0, atol=1e-12)


def test_known_flexion_is_recovered() -> None:
    a = human_joint_angles(_hand(flex=0.6, pip=0.4))
    assert a[JOINT_NAMES.index("index_mcp_flex")] == pytest.approx(0.6, abs=1e-9)
    assert a[JOINT_NAMES.index("index_pip")] == pytest.approx(0.4, abs=1e-9)
    assert a[JOINT_NAMES.index("index_mcp_abd")] == pytest.approx(0.0, abs=1e-9)


def test_left_hand_mirror_gives_same_angles(rng: np.random.Generator) -> None:
    kp = _hand(flex=0.5, pip=0.3) + 0.003 * rng.normal(size=(21, 3))
    left = kp * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(human_joint_angles(left, "left"), human_joint_angles(kp), atol=1e-12)
    batch = human_joint_angles(np.stack([kp, kp]))
    assert batch.shape == (2, 20)


def test_joint_map_retargeter_real_data(real_keypoints: np.ndarray) -> None:
    require_menagerie()
    r = build_retargeter(config_for("allegro"), "joint_map")
    cmds = r.retarget_sequence(real_keypoints[::20])
    lo, hi = r.robot.limits.T
    for c in cmds:
        assert np.all((c.q >= lo) & (c.q <= hi)) and c.penetration <= 1e-3
    flexed = r.retarget(_hand(flex=1.0, pip=0.8))
    assert flexed.position("ffj1") == pytest.approx(1.0, abs=0.05)  # mapped with sign +1
