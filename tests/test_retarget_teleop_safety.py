"""Teleoperation safety: hold, ease to neutral, velocity limits, never outside limits."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.retarget.teleop_safety import SafetyConfig, TeleopSafety

LIMITS = np.array([[-1.0, 1.0], [0.0, 2.0], [-0.5, 0.5]])
NEUTRAL = np.array([0.0, 0.5, 0.0])


def _safety(**kw: float) -> TeleopSafety:
    return TeleopSafety(LIMITS, NEUTRAL, SafetyConfig(**kw))


def test_rate_limit_and_clip() -> None:
    s = _safety(max_velocity=2.0)
    dt = 0.01
    s.step(NEUTRAL, 0.0)
    out = s.step([5.0, 5.0, -5.0], dt)  # far outside the limits
    assert out.limited and out.mode == "tracking"
    assert np.allclose(out.q - NEUTRAL, [0.02, 0.02, -0.02])
    for k in range(2, 300):
        out = s.step([5.0, 5.0, -5.0], k * dt)
    assert np.allclose(out.q, [1.0, 2.0, -0.5])  # reached the clipped target
    assert not out.limited


def test_hold_then_ease_to_neutral_then_resume_without_jump() -> None:
    s = _safety(max_velocity=100.0, hold_time=0.5, ease_time=1.0)
    target = np.array([0.8, 1.5, 0.4])
    t = 0.0
    for _ in range(10):
        out = s.step(target, t)
        t += 0.02
    assert np.allclose(out.q, target)
    modes, qs = [], []
    while t < 2.0:
        out = s.step(None, t)
        modes.append(out.mode)
        qs.append(out.q)
        t += 0.02
    qs_arr = np.array(qs)
    held = [q for q, m in zip(qs, modes, strict=True) if m == "holding"]
    assert held and all(np.allclose(q, target) for q in held)
    assert "easing" in modes and modes[-1] == "neutral"
    assert np.allclose(qs_arr[-1], NEUTRAL)
    # The ease is monotone in every joint (no overshoot).
    d = np.diff(qs_arr, axis=0)
    assert np.all(d * np.sign(NEUTRAL - target) >= -1e-12)
    # NaN means lost, too; resuming is rate-limited.
    s2 = _safety(max_velocity=1.0)
    s2.step(NEUTRAL, 0.0)
    assert s2.step([np.nan, 0, 0], 0.01).mode == "holding"
    out = s2.step([1.0, 2.0, 0.5], 0.02)
    assert np.max(np.abs(out.q - NEUTRAL)) <= 0.01 + 1e-12


def test_random_commands_never_leave_limits(rng: np.random.Generator) -> None:
    s = _safety(max_velocity=4.0, hold_time=0.1, ease_time=0.2)
    t = 0.0
    prev = s.q
    for _ in range(2000):
        dt = float(rng.uniform(0.0, 0.3))
        t += dt
        cmd = None if rng.random() < 0.2 else rng.uniform(-10, 10, 3)
        out = s.step(cmd, t)
        assert np.all(out.q >= LIMITS[:, 0]) and np.all(out.q <= LIMITS[:, 1])
        assert np.max(np.abs(out.q - prev)) <= 4.0 * min(dt, 0.2) + 1e-9
        prev = out.q


def test_bad_configuration() -> None:
    with pytest.raises(ConfigError, match="max_velocity must be > 0"):
        SafetyConfig(max_velocity=0.0)
    with pytest.raises(ConfigError, match=r"must be \(n, 2\)"):
        TeleopSafety(np.zeros(3), NEUTRAL)
    with pytest.raises(ConfigError, match="outside the joint limits"):
        TeleopSafety(LIMITS, [5.0, 0.5, 0.0])
    with pytest.raises(ConfigError, match="command has shape"):
        _safety().step([0.0], 0.0)
