"""The sections of a retarget config: frozen settings, each validated on construction.

Where the robot comes from (`RobotSource`), which human fingertip drives which robot site
(`FingertipSpec`), the joint map (`JointMapEntry`), couplings (`CouplingSpec`), the guarded
geom pairs (`CollisionGuard`), and the IK, safety, filter, pinch and gripper settings. The
scaling of the human hand into the palm frame is `handbridge.retarget.scaling`; the config
that holds them all, `handbridge.retarget.config`. Units: metres, radians, seconds, hertz.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError, choices
from handbridge.hand.joints import FINGERS, JOINT_NAMES, TIP_INDICES, Finger, Side

FilterKind = Literal["none", "lowpass", "one_euro"]


def check_floats(values: ArrayLike, n: int, what: str) -> tuple[float, ...]:
    """``values`` as ``n`` finite floats; ``what`` names the field in the error."""
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise RetargetConfigError(f"{what}: expected {n} finite numbers, got {values!r}")
    return tuple(float(v) for v in arr)


def check_positive(value: float, what: str, allow_zero: bool = False) -> float:
    """``value`` as a float > 0 (>= 0 with ``allow_zero``); ``what`` names the field."""
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise RetargetConfigError(
            f"{what} must be {'>= 0' if allow_zero else '> 0'}, got {value!r}"
        )
    return v


@dataclass(frozen=True)
class RobotSource:
    """Where the robot model comes from: a Menagerie name or a file."""

    menagerie: str | None = None
    """Menagerie robot name (``wonik_allegro``...), or None."""
    file: str | None = None
    """MJCF/URDF path (relative paths are relative to the config file), or None."""
    side: Side = "right"
    """``"right"`` or ``"left"``."""

    def __post_init__(self) -> None:
        if (self.menagerie is None) == (self.file is None):
            raise RetargetConfigError("robot: give exactly one of 'menagerie' or 'file'")
        if self.side not in ("right", "left"):
            raise RetargetConfigError(
                f"robot.side {self.side!r} is invalid; valid: {choices(['right', 'left'])}"
            )


@dataclass(frozen=True)
class FingertipSpec:
    """One human fingertip and the robot site it drives."""

    finger: Finger
    """Human finger (``thumb``, ``index``, ``middle``, ``ring``, ``little``)."""
    site: str
    """Robot site name; added to the model when ``body`` is given."""
    body: str | None = None
    """Body to attach a new site to, or None when the model already has ``site``."""
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(3,) [m] position of the new site in ``body``'s frame."""

    def __post_init__(self) -> None:
        if self.finger not in FINGERS:
            raise RetargetConfigError(
                f"fingertip finger {self.finger!r} is invalid; valid: {choices(FINGERS)}"
            )
        object.__setattr__(self, "pos", check_floats(self.pos, 3, f"fingertips.{self.finger}.pos"))

    @property
    def keypoint(self) -> int:
        """Index of the human tip keypoint (MediaPipe order)."""
        return TIP_INDICES[FINGERS.index(self.finger)]


@dataclass(frozen=True)
class JointMapEntry:
    """``q[robot] = scale * angle[human] + offset`` (clamped to the robot limits)."""

    human: str
    """Human joint name (`handbridge.hand.joints.JOINT_NAMES`)."""
    robot: str
    """Robot joint name."""
    scale: float = 1.0
    """Unitless gain."""
    offset: float = 0.0
    """[rad] offset."""

    def __post_init__(self) -> None:
        if self.human not in JOINT_NAMES:
            raise RetargetConfigError(
                f"joint_map: human joint {self.human!r} does not exist; "
                f"valid: {choices(JOINT_NAMES)}"
            )


@dataclass(frozen=True)
class CouplingSpec:
    """A joint the IK keeps coupled to another: ``q[joint] = ratio * q[follows] + offset``.

    Mirrors couplings of the real hand the model leaves to tendons (Shadow J1/J2).
    """

    joint: str
    """Robot joint whose angle the IK sets from ``follows``."""
    follows: str
    """Robot joint it follows."""
    ratio: float = 1.0
    """Angle of ``joint`` per angle of ``follows`` [rad/rad]."""
    offset: float = 0.0
    """Angle added to ``joint`` [rad]."""


@dataclass(frozen=True)
class CollisionGuard:
    """Geom pairs the IK keeps apart (mink ``CollisionAvoidanceLimit``)."""

    pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = ()
    """Pairs of body groups; every collision geom of a body in the first group is kept away from
    every collision geom of a body in the second."""
    min_distance: float = 0.002
    """[m] distance the IK keeps between guarded geoms."""
    detection_distance: float = 0.01
    """[m] distance at which a pair becomes active."""
    gain: float = 0.85
    """Approach speed factor in (0, 1]."""
    all_pairs: bool = False
    """Also guard every other geom pair MuJoCo may let collide (for hands whose phalanges touch
    the palm or neighbouring knuckles, the LEAP hand)."""
    exclude_resting: bool = False
    """Exclude from collision the body pairs already in contact at the neutral pose (model
    artefacts: overlapping URDF meshes, the DEX-EE knuckles), as an SRDF's disabled collisions
    (`RobotHand.exclude_resting_contacts`)."""

    def __post_init__(self) -> None:
        check_positive(self.min_distance, "collision.min_distance", allow_zero=True)
        check_positive(self.detection_distance, "collision.detection_distance")
        if not 0 < self.gain <= 1:
            raise RetargetConfigError(f"collision.gain must be in (0, 1], got {self.gain!r}")

    @property
    def bodies(self) -> tuple[str, ...]:
        """Every body named by the pairs."""
        return tuple(sorted({b for a, c in self.pairs for b in (*a, *c)}))


@dataclass(frozen=True)
class IKSettings:
    """Differential IK (mink) settings of the fingertip retargeter."""

    max_iterations: int = 2
    """IK iterations per frame (warm-started from the last output)."""
    position_cost: float = 1.0
    """Cost of the fingertip position tasks [1/m]."""
    posture_cost: float = 1e-3
    """Cost of the posture regulariser toward the neutral pose [1/rad]; keep it small (1e-3):
    1e-2 biases the tips by ~2 mm."""
    damping: float = 1e-6
    """Levenberg-Marquardt damping of the QP."""
    velocity_limit: float | None = 12.0
    """[rad/s] joint speed limit for teleoperation, or None for none."""
    max_step: float = 0.12
    """[rad] largest joint change of one IK iteration (a trust region: the collision limit is
    linearised and fails on larger steps), always applied."""
    rate: float = 30.0
    """[Hz] frame rate assumed when no timestamps are given."""
    converge_tolerance: float = 5e-4
    """[m] stop iterating once every tip is this close."""
    stall_error: float = 0.003
    """[m] a tip error above this with a step below `stall_step` is a stall."""
    stall_step: float = 1e-3
    """[rad] the largest joint step of a stalled iteration."""
    restart_iterations: int = 20
    """Iterations of the restart from the neutral pose after a stall."""
    success_tolerance: float = 0.01
    """[m] a tip further than this from its target is flagged unreachable (best effort)."""
    solver: str = "daqp"
    """QP solver name for qpsolvers."""
    tip_loss_delta: float | None = None
    """[m] tips further than this from their targets are weighted down (the Huber loss of the tip
    distance: quadratic within, linear beyond, as dex-retargeting's objective), so that one
    unreachable tip does not pull the others off theirs; None: least squares on every tip."""
    overshoot_shrink: float = 0.0
    """An iteration that makes the summed tip error worse is undone and retried with the trust
    region ``max_step`` scaled by this (in (0, 1); the retry counts against ``max_iterations``);
    0: the frame's iterations end there."""
    finger_search: bool = True
    """Where the fingers share no joint (a fixed palm, hinges), solve each finger on its own,
    compiled, with a global search over its joint box (`handbridge.retarget.finger_search`); only
    fingers that would come closer than ``collision.min_distance`` to a guarded geom take the QP.
    False: every finger takes the QP iterations, and restarts after stalls."""

    def __post_init__(self) -> None:
        if int(self.max_iterations) < 1 or int(self.restart_iterations) < 0:
            raise RetargetConfigError(
                f"ik.max_iterations must be >= 1 and ik.restart_iterations >= 0, got "
                f"{self.max_iterations!r}, {self.restart_iterations!r}"
            )
        for name in ("position_cost", "rate", "converge_tolerance", "stall_error", "max_step"):
            check_positive(getattr(self, name), f"ik.{name}")
        for name in ("posture_cost", "damping", "stall_step", "success_tolerance"):
            check_positive(getattr(self, name), f"ik.{name}", allow_zero=True)
        if self.velocity_limit is not None:
            check_positive(self.velocity_limit, "ik.velocity_limit")
        if self.tip_loss_delta is not None:
            check_positive(self.tip_loss_delta, "ik.tip_loss_delta")
        if not isinstance(self.finger_search, bool):
            raise RetargetConfigError(
                f"ik.finger_search must be true or false, got {self.finger_search!r}"
            )
        if not 0.0 <= float(self.overshoot_shrink) < 1.0:
            raise RetargetConfigError(
                f"ik.overshoot_shrink must be in [0, 1), got {self.overshoot_shrink!r}"
            )


@dataclass(frozen=True)
class SafetySettings:
    """Hard guarantees on every output."""

    penetration_tolerance: float = 0.001
    """[m] deepest penetration allowed between any two robot geoms that may collide (MuJoCo's own
    collision detection decides)."""
    backoff_steps: int = 8
    """Bisection steps toward the last safe command when it is exceeded."""
    pair_clearance: float = 0.005
    """[m] gap the pair guard (two hands in one world) keeps between the two hands' geoms
    in every pair command, on top of the tolerance: contacts between the hands must be at
    least ``pair_clearance - penetration_tolerance`` apart, so the simulated hands, whose
    bases and fingers lag their commands, do not press into each other (0: the tolerance
    only). One hand ignores it."""

    def __post_init__(self) -> None:
        check_positive(self.penetration_tolerance, "safety.penetration_tolerance", allow_zero=True)
        check_positive(self.pair_clearance, "safety.pair_clearance", allow_zero=True)
        if int(self.backoff_steps) < 1:
            raise RetargetConfigError(
                f"safety.backoff_steps must be >= 1, got {self.backoff_steps}"
            )


@dataclass(frozen=True)
class FilterSettings:
    """Optional jitter filter on the scaled fingertip targets."""

    kind: FilterKind = "none"
    """``none``, ``lowpass`` (exponential, factor ``alpha``) or ``one_euro``."""
    alpha: float = 0.5
    """Low-pass smoothing factor in (0, 1] (1 = no smoothing)."""
    min_cutoff: float = 1.0
    """[Hz] One Euro minimum cutoff frequency."""
    beta: float = 20.0
    """[s/m] One Euro speed coefficient."""
    d_cutoff: float = 1.0
    """[Hz] One Euro cutoff for the derivative."""

    def __post_init__(self) -> None:
        if self.kind not in get_args(FilterKind):
            raise RetargetConfigError(
                f"filter.kind {self.kind!r} is invalid; valid: {choices(get_args(FilterKind))}"
            )
        if not 0 < self.alpha <= 1:
            raise RetargetConfigError(f"filter.alpha must be in (0, 1], got {self.alpha!r}")
        check_positive(self.min_cutoff, "filter.min_cutoff")
        check_positive(self.beta, "filter.beta", allow_zero=True)
        check_positive(self.d_cutoff, "filter.d_cutoff")


@dataclass(frozen=True)
class PinchSettings:
    """Pinch preservation of the fingertip retargeter (`handbridge.retarget.pinch`)."""

    enabled: bool = True
    """Keep pinches: when the human thumb and another fingertip come within ``enter``, the
    robot's thumb and that finger are brought together too."""
    enter: float = 0.02
    """[m] human thumb-finger tip distance below which a pair pinches."""
    exit: float = 0.03
    """[m] distance above which a pinching pair lets go (hysteresis, > ``enter``)."""
    human_contact: float = 0.012
    """[m] human tip keypoint distance when the pads touch (finger thickness); the robot closes
    to its own pad contact at this distance, and opens by ``scale`` times the human excess above
    it."""

    def __post_init__(self) -> None:
        check_positive(self.enter, "pinch.enter")
        check_positive(self.human_contact, "pinch.human_contact", allow_zero=True)
        if not self.exit > self.enter:
            raise RetargetConfigError(
                f"pinch.exit ({self.exit}) must exceed pinch.enter ({self.enter})"
            )
        if not isinstance(self.enabled, bool):
            raise RetargetConfigError(f"pinch.enabled must be true or false, got {self.enabled!r}")


@dataclass(frozen=True)
class GripperSettings:
    """Pinch aperture -> parallel-gripper opening."""

    closed_aperture: float = 0.02
    """[m] human thumb-index tip distance that closes the gripper."""
    open_aperture: float = 0.10
    """[m] human distance that opens it fully."""
    left_pad: str = "left_pad"
    """Body of one finger pad (to measure the opening)."""
    right_pad: str = "right_pad"
    """Body of the other pad."""
    table_points: int = 17
    """Samples of the control range used to tabulate opening vs pose."""

    def __post_init__(self) -> None:
        check_positive(self.closed_aperture, "gripper.closed_aperture", allow_zero=True)
        if self.open_aperture <= self.closed_aperture:
            raise RetargetConfigError(
                f"gripper.open_aperture ({self.open_aperture}) must exceed "
                f"closed_aperture ({self.closed_aperture})"
            )
        if int(self.table_points) < 3:
            raise RetargetConfigError(f"gripper.table_points must be >= 3, got {self.table_points}")


__all__ = [
    "CollisionGuard",
    "CouplingSpec",
    "FilterKind",
    "FilterSettings",
    "FingertipSpec",
    "GripperSettings",
    "IKSettings",
    "JointMapEntry",
    "PinchSettings",
    "RobotSource",
    "SafetySettings",
    "check_floats",
    "check_positive",
]
