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

`WristSafety` does the same for the robot's root pose (the floating base): the mapped
wrist target is clamped into a workspace box and approached within speed and
acceleration limits (linear and angular), and held where it is when tracking is lost.
`WristFollower` puts the workspace map (`handbridge.retarget.workspace.WristMapper`), its
clutch and `WristSafety` together: human wrist in, safe root pose out.

Units: rad (or m for slide joints), m, s, rad/s, m/s, m/s^2, rad/s^2.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, check_positive

if TYPE_CHECKING:
    from handbridge.retarget.workspace import WristMapper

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
        check_positive(self, ("max_velocity", "ease_time", "max_dt"), "safety ")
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


# --------------------------------------------------------------------------- wrist

WristMode = Literal["tracking", "holding", "clutched"]
"""``tracking`` the mapped wrist, ``holding`` the last pose (tracking lost), ``clutched``
(the clutch is engaged: the robot stays, the human may move)."""


@dataclass(frozen=True)
class WristSafetyConfig:
    """Limits on the robot root's motion (`WristSafety`)."""

    max_speed: float = 0.5
    """Largest root speed [m/s]."""
    max_angular_speed: float = 3.0
    """Largest root turn rate [rad/s]."""
    max_acceleration: float = 4.0
    """Largest change of the root's velocity [m/s^2] (also how fast it stops)."""
    max_angular_acceleration: float = 30.0
    """Largest change of the root's turn rate [rad/s^2]."""
    box_min: tuple[float, float, float] = (-0.5, -0.5, 0.35)
    """(3,) [m] lower corner of the box the root stays in (world; the table top is 0.40)."""
    box_max: tuple[float, float, float] = (0.5, 0.5, 1.1)
    """(3,) [m] upper corner of that box."""
    max_dt: float = 0.2
    """Largest time step [s] credited to the limits (a stalled loop permits no jump)."""

    def __post_init__(self) -> None:
        positive = (
            "max_speed",
            "max_angular_speed",
            "max_acceleration",
            "max_angular_acceleration",
            "max_dt",
        )
        check_positive(self, positive, "wrist safety ")
        lo = np.asarray(self.box_min, dtype=float)
        hi = np.asarray(self.box_max, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo) & np.isfinite(hi)):
            raise ConfigError("wrist safety box_min and box_max must be 3 finite numbers [m]")
        if np.any(lo >= hi):
            raise ConfigError(
                f"wrist safety box_min {lo.tolist()} must be below box_max {hi.tolist()} on "
                "every axis"
            )
        object.__setattr__(self, "box_min", tuple(lo.tolist()))
        object.__setattr__(self, "box_max", tuple(hi.tolist()))


class SafeWrist(NamedTuple):
    """One output of `WristSafety.step`."""

    pose: np.ndarray
    """(4, 4) the root_to_world pose to command [m]."""
    mode: WristMode
    """What the filter did this frame."""
    limited: bool
    """Whether a speed or acceleration limit cut the motion this frame."""
    boxed: bool
    """Whether the target lay outside the workspace box and was clamped into it."""


def quat_from_rotation(r: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z), w >= 0, of a (3, 3) rotation (MuJoCo's
    ``mju_mat2Quat``: well conditioned at every angle, a half turn included)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=np.float64).reshape(9))
    if q[0] < 0:
        q = -q
    return np.asarray(q / math.sqrt(float(q @ q)))


def pose7(pose: ArrayLike) -> np.ndarray:
    """(7,) position [m] + quaternion (w, x, y, z) of a (4, 4) pose."""
    m = np.asarray(pose, dtype=float)
    return np.concatenate([m[:3, 3], quat_from_rotation(m[:3, :3])])


def _rotvec(r: np.ndarray) -> np.ndarray:
    """(3,) rotation vector [rad] of a (3, 3) rotation (angles up to pi)."""
    v = np.empty(3)
    mujoco.mju_quat2Vel(v, quat_from_rotation(r), 1.0)
    return v


def _exp(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a rotation vector ``w`` (3,) [rad]."""
    theta = math.sqrt(float(w @ w))
    if theta < 1e-12:
        return np.eye(3)
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, w / theta, theta)
    return _matrix(q)


def _matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion ``q`` (4,) (w, x, y, z)."""
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


Vec3 = tuple[float, float, float]
"""A 3-vector as Python floats: `WristSafety.step`'s translation and rate arithmetic runs on
these (numpy's per-call cost on 3-vectors was most of the wrist stage's time); each
operation is the IEEE one numpy does element by element, and the lengths sum the squares
in the order of numpy's ``dot`` for three elements, so the results are the same bits."""


def _length(v: Vec3) -> float:
    """Euclidean length of a 3-vector."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _limited(velocity: Vec3, gap: Vec3, dt: float, v_max: float, a_max: float) -> tuple[Vec3, bool]:
    """The next velocity toward a goal ``gap`` away, at most ``v_max`` and changing by at
    most ``a_max`` dt, slow enough to stop at the goal at ``a_max``; and whether a limit
    acted."""
    d = _length(gap)
    want = (gap[0] / dt, gap[1] / dt, gap[2] / dt) if dt > 0 else (0.0, 0.0, 0.0)
    cap = min(v_max, math.sqrt(2.0 * a_max * d))
    speed = _length(want)
    limited = speed > cap + 1e-12
    if limited:
        f = cap / speed
        want = (want[0] * f, want[1] * f, want[2] * f)
    change = (want[0] - velocity[0], want[1] - velocity[1], want[2] - velocity[2])
    step = a_max * dt
    norm = _length(change)
    if norm > step + 1e-12:
        f = step / norm
        change = (change[0] * f, change[1] * f, change[2] * f)
        limited = True
    return (velocity[0] + change[0], velocity[1] + change[1], velocity[2] + change[2]), limited


def _clip(v: Vec3, lo: Vec3, hi: Vec3) -> Vec3:
    """``v`` clamped into the box [lo, hi] (``np.clip``'s max, then min)."""
    return (
        min(max(v[0], lo[0]), hi[0]),
        min(max(v[1], lo[1]), hi[1]),
        min(max(v[2], lo[2]), hi[2]),
    )


def _pose(rot: np.ndarray, pos: Vec3) -> np.ndarray:
    """(4, 4) pose of a (3, 3) rotation and a (3,) position (what
    `handbridge.transforms.transform_from` makes of one, without its broadcasting)."""
    out = np.zeros((4, 4))
    out[:3, :3] = rot
    out[:3, 3] = pos
    out[3, 3] = 1.0
    return out


class WristSafety:
    """Box-clamp and speed/acceleration-limit the root pose; hold it on tracking loss.

    Args:
        start: (4, 4) root_to_world pose the robot is at.
        config: the limits.
    """

    def __init__(self, start: ArrayLike, config: WristSafetyConfig | None = None) -> None:
        self.config = config or WristSafetyConfig()
        self.reset(start)

    def reset(self, pose: ArrayLike) -> None:
        """Forget the motion; the root is at ``pose`` (4, 4), at rest."""
        from handbridge.retarget.workspace import check_rigid

        m = check_rigid(pose, "wrist start pose")
        x, y, z = m[:3, 3].tolist()
        self._pos: Vec3 = (x, y, z)
        self._rot = m[:3, :3].copy()
        self._vel: Vec3 = (0.0, 0.0, 0.0)
        self._omega: Vec3 = (0.0, 0.0, 0.0)
        self._t: float | None = None

    @property
    def pose(self) -> np.ndarray:
        """(4, 4) the last output."""
        return _pose(self._rot, self._pos)

    def step(self, target: ArrayLike | None, t: float, mode: WristMode = "tracking") -> SafeWrist:
        """Move toward ``target`` (4, 4) (None: hold where it is) within the limits.

        Args:
            target: the mapped root_to_world pose, or None to hold (tracking lost, or
                clutched).
            t: frame time [s], non-decreasing.
            mode: what to report when ``target`` is given (`WristFollower` passes its
                mode; with None, ``holding`` unless ``clutched``).
        """
        cfg = self.config
        lo, hi = cfg.box_min, cfg.box_max
        dt = 0.0 if self._t is None else min(max(t - self._t, 0.0), cfg.max_dt)
        self._t = t
        boxed = False
        if target is None:
            goal_p, goal_r = self._pos, self._rot
            mode = "clutched" if mode == "clutched" else "holding"
        else:
            m = np.asarray(target, dtype=float)
            x, y, z = m[:3, 3].tolist()
            goal_p = _clip((x, y, z), lo, hi)
            boxed = goal_p != (x, y, z)
            goal_r = m[:3, :3]
        if dt <= 0.0:  # the first frame (or a repeated time): nothing may move yet
            return SafeWrist(self.pose, mode, target is not None, boxed)
        pos = self._pos
        gap = (goal_p[0] - pos[0], goal_p[1] - pos[1], goal_p[2] - pos[2])
        vel, lim_v = _limited(self._vel, gap, dt, cfg.max_speed, cfg.max_acceleration)
        self._vel = vel
        self._pos = _clip(
            (pos[0] + vel[0] * dt, pos[1] + vel[1] * dt, pos[2] + vel[2] * dt), lo, hi
        )
        x, y, z = _rotvec(goal_r @ self._rot.T).tolist()  # world-frame rotation still to make
        w, lim_w = _limited(
            self._omega, (x, y, z), dt, cfg.max_angular_speed, cfg.max_angular_acceleration
        )
        self._omega = w
        self._rot = _exp(np.array((w[0] * dt, w[1] * dt, w[2] * dt))) @ self._rot
        self._rot = _matrix(quat_from_rotation(self._rot))  # a rotation despite round-off
        return SafeWrist(self.pose, mode, lim_v or lim_w, boxed)


@dataclass(frozen=True)
class WristDrive:
    """How the loop drives a floating robot base from the human wrist."""

    follow: bool = True
    """Drive the base from the wrist; False: the base stays at its mount."""
    workspace: Any = None
    """The `handbridge.retarget.workspace.WorkspaceMap`; None: the default map."""
    limits: WristSafetyConfig = field(default_factory=WristSafetyConfig)
    """Speed, acceleration and workspace-box limits."""
    clutch: tuple[tuple[float, float], ...] = ()
    """Scripted clutch: (start, end) frame times [s] during which the robot holds still
    while the human moves; at each end the map re-centres (scripted runs, tests)."""

    def __post_init__(self) -> None:
        spans = []
        for span in self.clutch:
            a, b = (float(v) for v in span)
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                raise ConfigError(f"clutch span must be START < END [s]; got {span!r}")
            spans.append((a, b))
        object.__setattr__(self, "clutch", tuple(spans))
        if not isinstance(self.limits, WristSafetyConfig):
            raise ConfigError(f"wrist limits must be a WristSafetyConfig; got {self.limits!r}")

    def to_record(self) -> dict[str, Any]:
        """JSON-able dict (`from_record` inverts it)."""
        ws = self.workspace
        return {
            "follow": self.follow,
            "workspace": None if ws is None else dataclasses.asdict(ws),
            "limits": dataclasses.asdict(self.limits),
            "clutch": [list(s) for s in self.clutch],
        }

    @classmethod
    def from_record(cls, record: Any) -> WristDrive:
        """Inverse of `to_record`.

        Raises:
            ConfigError: not such a record, unknown keys or bad values.
        """
        from handbridge.retarget.workspace import WorkspaceMap

        if not isinstance(record, dict) or not set(record) <= {
            "follow",
            "workspace",
            "limits",
            "clutch",
        }:
            raise ConfigError(f"wrist drive record is malformed: {record!r:.80}")
        try:
            ws = record.get("workspace")
            return cls(
                follow=bool(record.get("follow", True)),
                workspace=None if ws is None else WorkspaceMap(**ws),
                limits=WristSafetyConfig(**record.get("limits", {})),
                clutch=tuple(tuple(s) for s in record.get("clutch", ())),
            )
        except TypeError as exc:
            raise ConfigError(f"wrist drive record is malformed: {exc}") from None


class WristFollower:
    """The human wrist drives the robot root: map, clutch, limits (see the module docstring).

    Args:
        mapper: the workspace map and root offset (`WristMapper`).
        start: (4, 4) root_to_world where the robot root is now.
        config: the wrist limits.
    """

    def __init__(
        self,
        mapper: WristMapper,
        start: ArrayLike,
        config: WristSafetyConfig | None = None,
        schedule: tuple[tuple[float, float], ...] = (),
    ) -> None:
        self.mapper = mapper
        self.safety = WristSafety(start, config)
        self.schedule = WristDrive(clutch=schedule).clutch
        self._clutched = False
        self._engaged = False
        self._recentre = False

    @property
    def clutched(self) -> bool:
        """Whether the clutch is engaged (the robot root holds still)."""
        return self._clutched

    def clutch(self, engaged: bool) -> None:
        """Engage (the robot stays while the human moves) or release the clutch; on
        release the map is re-centred at the next tracked wrist, so the robot goes on
        from where it is."""
        self._clutched = bool(engaged)

    def recentre(self) -> None:
        """Re-centre at the next tracked wrist without moving the robot (a clutch press
        and release in one)."""
        self._recentre = True

    def step(self, hand_to_left: ArrayLike | None, t: float) -> SafeWrist:
        """The safe root pose for this frame's human wrist (None: tracking lost)."""
        engaged = self._clutched or any(a <= t < b for a, b in self.schedule)
        if self._engaged and not engaged:
            self._recentre = True
        self._engaged = engaged
        if engaged:
            return self.safety.step(None, t, "clutched")
        if hand_to_left is None or not np.isfinite(hand_to_left).all():
            return self.safety.step(None, t)
        if self._recentre:
            self.mapper.recentre(hand_to_left, self.safety.pose)
            self._recentre = False
        return self.safety.step(self.mapper.target(hand_to_left), t)


__all__ = [
    "SafeTarget",
    "SafeWrist",
    "SafetyConfig",
    "SafetyMode",
    "TeleopSafety",
    "WristDrive",
    "WristFollower",
    "WristMode",
    "WristSafety",
    "WristSafetyConfig",
    "pose7",
    "quat_from_rotation",
]
