"""Teleoperation safety: what reaches the robot when tracking is lost or jumps.

`TeleopSafety` sits between the retargeter and the robot (or simulation). Every frame it
takes the commanded joint targets, or nothing when tracking is lost, and returns targets
that are always inside the joint limits and never move a joint faster than its velocity
limit:

- tracking: the command, clipped into the limits, approached at <= ``max_velocity``;
- lost for up to ``hold_time``: the last valid command is held;
- lost longer: the targets ease from the held command to the neutral pose over
  ``ease_time`` (a smooth cosine blend), then stay at neutral;
- tracking again: the new command is approached from wherever the robot is, at the
  velocity limit (no jump).

Units: rad (or m for slide joints), s, rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError

SafetyMode = Literal["tracking", "holding", "easing", "neutral"]


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of `TeleopSafety`."""

    max_velocity: float = 3.0
    """Largest joint speed [rad/s] (or [m/s]); the Allegro's servos manage ~6 rad/s."""
    hold_time: float = 0.5
    """How long the last command is held after tracking is lost [s]."""
    ease_time: float = 1.5
    """How long the ease from the held command to the neutral pose takes [s]."""
    max_dt: float = 0.2
    """Largest time step credited to the velocity limit [s] (a stalled loop must not
    permit a jump when it resumes)."""

    def __post_init__(self) -> None:
        for name in ("max_velocity", "ease_time", "max_dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"safety {name} must be > 0, got {value!r}")
        if not (math.isfinite(self.hold_time) and self.hold_time >= 0):
            raise ConfigError(f"safety hold_time must be >= 0 [s], got {self.hold_time!r}")


class SafeTarget(NamedTuple):
    """One output of `TeleopSafety.step`."""

    q: np.ndarray
    """(n,) joint targets [rad], inside the limits."""
    mode: SafetyMode
    """What the filter did this frame."""
    limited: bool
    """Whether the velocity limit cut the motion this frame."""


class TeleopSafety:
    """Hold, ease to neutral, rate-limit and clip joint targets (see the module docstring).

    Args:
        limits: (n, 2) [rad] lower/upper joint limits (±inf for an unlimited joint).
        neutral: (n,) [rad] the pose to ease to; also the assumed start pose.
        config: speeds and times.

    Raises:
        ConfigError: bad shapes, lower > upper, or a neutral pose outside the limits.
    """

    def __init__(
        self, limits: ArrayLike, neutral: ArrayLike, config: SafetyConfig | None = None
    ) -> None:
        lim = np.array(limits, dtype=float)
        if lim.ndim != 2 or lim.shape[1] != 2 or lim.shape[0] == 0:
            raise ConfigError(f"safety limits must be (n, 2), got shape {lim.shape}")
        if np.any(lim[:, 0] > lim[:, 1]) or np.isnan(lim).any():
            raise ConfigError("safety limits must have lower <= upper for every joint")
        home = np.array(neutral, dtype=float)
        if home.shape != (lim.shape[0],) or not np.isfinite(home).all():
            raise ConfigError(
                f"neutral pose must be ({lim.shape[0]},) finite values, got shape {home.shape}"
            )
        if np.any(home < lim[:, 0]) or np.any(home > lim[:, 1]):
            raise ConfigError("the neutral pose lies outside the joint limits")
        self.limits = lim
        self.neutral = home
        self.config = config or SafetyConfig()
        self.reset()

    def reset(self, q: ArrayLike | None = None) -> None:
        """Forget history; the robot is taken to be at ``q`` (default: neutral)."""
        start = self.neutral if q is None else np.asarray(q, dtype=float)
        self._q = np.clip(start, self.limits[:, 0], self.limits[:, 1])
        self._t: float | None = None
        self._last_valid: np.ndarray | None = None
        self._lost_since: float | None = None

    @property
    def q(self) -> np.ndarray:
        """(n,) the last output [rad]."""
        return self._q.copy()

    def step(self, target: ArrayLike | None, t: float) -> SafeTarget:
        """Filter one frame's command.

        Args:
            target: (n,) commanded joint targets [rad], or None when tracking is lost (a
                target with a NaN counts as lost).
            t: frame time [s], non-decreasing.

        Returns:
            The safe targets, the mode, and whether the velocity limit acted.
        """
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        dt = 0.0 if self._t is None else min(max(t - self._t, 0.0), self.config.max_dt)
        self._t = t
        goal: np.ndarray
        mode: SafetyMode
        wanted = None if target is None else np.asarray(target, dtype=float)
        if wanted is not None and wanted.shape != self._q.shape:
            raise ConfigError(f"command has shape {wanted.shape}, the robot has {self._q.shape}")
        if wanted is not None and np.isfinite(wanted).all():
            goal = np.clip(wanted, lo, hi)
            self._last_valid = goal
            self._lost_since = None
            mode = "tracking"
        else:
            if self._lost_since is None:
                self._lost_since = t
            lost_for = t - self._lost_since
            held = self._last_valid if self._last_valid is not None else self._q
            if lost_for <= self.config.hold_time:
                goal, mode = held, "holding"
            else:
                s = min((lost_for - self.config.hold_time) / self.config.ease_time, 1.0)
                w = 0.5 - 0.5 * math.cos(math.pi * s)  # smooth start and stop
                goal = (1.0 - w) * held + w * self.neutral
                mode = "easing" if s < 1.0 else "neutral"
        step = goal - self._q
        bound = self.config.max_velocity * dt
        limited = bool(np.any(np.abs(step) > bound + 1e-12))
        q = self._q + np.clip(step, -bound, bound)
        # Clip last: nothing the filter returns is ever outside the limits.
        self._q = np.clip(q, lo, hi)
        return SafeTarget(self._q.copy(), mode, limited)


__all__ = ["SafeTarget", "SafetyConfig", "SafetyMode", "TeleopSafety"]
