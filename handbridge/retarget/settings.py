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
    """Where the robot model comes from: a Menagerie name or a file.

    Attributes:
        menagerie: Menagerie robot name (``wonik_allegro``...), or None.
        file: MJCF/URDF path (relative paths are relative to the config file), or None.
        side: ``"right"`` or ``"left"``.
    """

    menagerie: str | None = None
    file: str | None = None
    side: Side = "right"

    def __post_init__(self) -> None:
        if (self.menagerie is None) == (self.file is None):
            raise RetargetConfigError("robot: give exactly one of 'menagerie' or 'file'")
        if self.side not in ("right", "left"):
            raise RetargetConfigError(
                f"robot.side {self.side!r} is invalid; valid: {choices(['right', 'left'])}"
            )


@dataclass(frozen=True)
class FingertipSpec:
    """One human fingertip and the robot site it drives.

    Attributes:
        finger: Human finger (``thumb``, ``index``, ``middle``, ``ring``, ``little``).
        site: Robot site name; added to the model when ``body`` is given.
        body: Body to attach a new site to, or None when the model already has ``site``.
        pos: (3,) [m] position of the new site in ``body``'s frame.
    """

    finger: Finger
    site: str
    body: str | None = None
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)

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
    """``q[robot] = scale * angle[human] + offset`` (clamped to the robot limits).

    Attributes:
        human: Human joint name (`handbridge.hand.joints.JOINT_NAMES`).
        robot: Robot joint name.
        scale: Unitless gain.
        offset: [rad] offset.
    """

    human: str
    robot: str
    scale: float = 1.0
    offset: float = 0.0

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
    follows: str
    ratio: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class CollisionGuard:
    """Geom pairs the IK keeps apart (mink ``CollisionAvoidanceLimit``).

    Attributes:
        pairs: Pairs of body groups; every collision geom of a body in the first group is
            kept away from every collision geom of a body in the second.
        min_distance: [m] distance the IK keeps between guarded geoms.
        detection_distance: [m] distance at which a pair becomes active.
        gain: Approach speed factor in (0, 1].
        all_pairs: Also guard every other geom pair MuJoCo may let collide (for hands
            whose phalanges touch the palm or neighbouring knuckles, the LEAP hand).
        exclude_resting: Exclude from collision the body pairs already in contact at the
            neutral pose (model artefacts: overlapping URDF meshes, the DEX-EE knuckles),
            as an SRDF's disabled collisions (`RobotHand.exclude_resting_contacts`).
    """

    pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = ()
    min_distance: float = 0.002
    detection_distance: float = 0.01
    gain: float = 0.85
    all_pairs: bool = False
    exclude_resting: bool = False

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
    """Differential IK (mink) settings of the fingertip retargeter.

    Attributes:
        max_iterations: IK iterations per frame (warm-started from the last output).
        position_cost: Cost of the fingertip position tasks [1/m].
        posture_cost: Cost of the posture regulariser toward the neutral pose [1/rad];
            keep it small (1e-3): 1e-2 biases the tips by ~2 mm.
        damping: Levenberg-Marquardt damping of the QP.
        velocity_limit: [rad/s] joint speed limit for teleoperation, or None for none.
        max_step: [rad] largest joint change of one IK iteration (a trust region: the
            collision limit is linearised and fails on larger steps), always applied.
        rate: [Hz] frame rate assumed when no timestamps are given.
        converge_tolerance: [m] stop iterating once every tip is this close.
        stall_error: [m] a tip error above this with a step below `stall_step` is a stall.
        stall_step: [rad] the largest joint step of a stalled iteration.
        restart_iterations: Iterations of the restart from the neutral pose after a stall.
        success_tolerance: [m] a tip further than this from its target is flagged
            unreachable (best effort).
        solver: QP solver name for qpsolvers.
        tip_loss_delta: [m] tips further than this from their targets are weighted down
            (the Huber loss of the tip distance: quadratic within, linear beyond, as
            dex-retargeting's objective), so that one unreachable tip does not pull the
            others off theirs; None: least squares on every tip.
        overshoot_shrink: an iteration that makes the summed tip error worse is undone and
            retried with the trust region ``max_step`` scaled by this (in (0, 1); the
            retry counts against ``max_iterations``); 0: the frame's iterations end there.
        finger_search: where the fingers share no joint (a fixed palm, hinges), solve
            each finger on its own, compiled, with a global search over its joint box
            (`handbridge.retarget.finger_search`); only fingers that would come closer
            than ``collision.min_distance`` to a guarded geom take the QP. False: every
            finger takes the QP iterations, and restarts after stalls.
    """

    max_iterations: int = 2
    position_cost: float = 1.0
    posture_cost: float = 1e-3
    damping: float = 1e-6
    velocity_limit: float | None = 12.0
    max_step: float = 0.12
    rate: float = 30.0
    converge_tolerance: float = 5e-4
    stall_error: float = 0.003
    stall_step: float = 1e-3
    restart_iterations: int = 20
    success_tolerance: float = 0.01
    solver: str = "daqp"
    tip_loss_delta: float | None = None
    overshoot_shrink: float = 0.0
    finger_search: bool = True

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
    """Hard guarantees on every output.

    Attributes:
        penetration_tolerance: [m] deepest penetration allowed between any two robot
            geoms that may collide (MuJoCo's own collision detection decides).
        backoff_steps: Bisection steps toward the last safe command when it is exceeded.
    """

    penetration_tolerance: float = 0.001
    backoff_steps: int = 8

    def __post_init__(self) -> None:
        check_positive(self.penetration_tolerance, "safety.penetration_tolerance", allow_zero=True)
        if int(self.backoff_steps) < 1:
            raise RetargetConfigError(
                f"safety.backoff_steps must be >= 1, got {self.backoff_steps}"
            )


@dataclass(frozen=True)
class FilterSettings:
    """Optional jitter filter on the scaled fingertip targets.

    Attributes:
        kind: ``none``, ``lowpass`` (exponential, factor ``alpha``) or ``one_euro``.
        alpha: Low-pass smoothing factor in (0, 1] (1 = no smoothing).
        min_cutoff: [Hz] One Euro minimum cutoff frequency.
        beta: [s/m] One Euro speed coefficient.
        d_cutoff: [Hz] One Euro cutoff for the derivative.
    """

    kind: FilterKind = "none"
    alpha: float = 0.5
    min_cutoff: float = 1.0
    beta: float = 20.0
    d_cutoff: float = 1.0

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
    """Pinch preservation of the fingertip retargeter (`handbridge.retarget.pinch`).

    Attributes:
        enabled: Keep pinches: when the human thumb and another fingertip come within
            ``enter``, the robot's thumb and that finger are brought together too.
        enter: [m] human thumb-finger tip distance below which a pair pinches.
        exit: [m] distance above which a pinching pair lets go (hysteresis, > ``enter``).
        human_contact: [m] human tip keypoint distance when the pads touch (finger
            thickness); the robot closes to its own pad contact at this distance, and
            opens by ``scale`` times the human excess above it.
    """

    enabled: bool = True
    enter: float = 0.02
    exit: float = 0.03
    human_contact: float = 0.012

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
    """Pinch aperture -> parallel-gripper opening.

    Attributes:
        closed_aperture: [m] human thumb-index tip distance that closes the gripper.
        open_aperture: [m] human distance that opens it fully.
        left_pad: Body of one finger pad (to measure the opening).
        right_pad: Body of the other pad.
        table_points: Samples of the control range used to tabulate opening vs pose.
    """

    closed_aperture: float = 0.02
    open_aperture: float = 0.10
    left_pad: str = "left_pad"
    right_pad: str = "right_pad"
    table_points: int = 17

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
