"""Per-robot retargeting configs: frozen dataclasses and the one YAML loader.

A config (``handbridge/data/robots/<name>.yaml``) says which robot model to load, which human
fingertips drive which robot sites (and where to add those sites when the model has none),
how human keypoints are scaled and placed into the robot palm frame, the joint-space map,
the joints to freeze and couple, the geom pairs to keep apart, the IK, safety and filter
settings. `load_config` reads it with ``yaml.safe_load``; `RetargetConfig.validate` checks
every name against the model and lists what exists when one is wrong.

Units: metres, radians, seconds, hertz.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import yaml
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError, RobotModelError, choices
from handbridge.hand.joints import BASE_INDICES, FINGERS, JOINT_NAMES, TIP_INDICES, Finger, Side
from handbridge.methods import RETARGET_METHODS
from handbridge.methods import RetargetMethod as Method
from handbridge.resources import data_path
from handbridge.retarget.robot import RobotHand, SiteSpec

FilterKind = Literal["none", "lowpass", "one_euro"]
RobotKind = Literal["hand", "gripper"]

CONFIG_DIR = data_path("robots")
"""Folder of the shipped configs (``handbridge/data/robots``, package data)."""


def _floats(values: ArrayLike, n: int, what: str) -> tuple[float, ...]:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise RetargetConfigError(f"{what}: expected {n} finite numbers, got {values!r}")
    return tuple(float(v) for v in arr)


def _positive(value: float, what: str, allow_zero: bool = False) -> float:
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
        object.__setattr__(self, "pos", _floats(self.pos, 3, f"fingertips.{self.finger}.pos"))

    @property
    def keypoint(self) -> int:
        """Index of the human tip keypoint (MediaPipe order)."""
        return TIP_INDICES[FINGERS.index(self.finger)]


@dataclass(frozen=True)
class HandScaling:
    """Human hand frame -> robot palm frame: ``p_palm = rotation @ (scale * p_hand) +
    translation``.

    Attributes:
        scale: Hand-size ratio robot / human (unitless, > 0).
        rotation: (3, 3) orthonormal matrix, columns = human hand axes in the palm frame.
            A left hand's frame is the mirror of a right hand's (x -> -x), so a left robot
            whose palm frame is not mirrored needs a reflection (det -1) here.
        translation: (3,) [m] the human wrist (hand-frame origin) in the palm frame.
        finger_scales: Per-finger length factors about each finger's base keypoint
            (finger -> factor, unitless; 1 where not given).
        finger_offsets: Per-finger shifts (finger -> (3,) [m], palm frame) added to that
            finger's targets: a thumb mounted across the palm (the DEX-EE's) takes its
            targets about its own base.
    """

    scale: float = 1.0
    rotation: tuple[tuple[float, float, float], ...] = ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    finger_scales: tuple[tuple[str, float], ...] = ()
    finger_offsets: tuple[tuple[str, tuple[float, float, float]], ...] = ()

    def __post_init__(self) -> None:
        _positive(self.scale, "scaling.scale")
        fo = self.finger_offsets
        offsets = list(fo.items()) if isinstance(fo, Mapping) else list(fo)
        for finger, _ in offsets:
            if finger not in FINGERS:
                raise RetargetConfigError(
                    f"scaling.finger_offsets: finger {finger!r} is invalid; "
                    f"valid: {choices(FINGERS)}"
                )
        object.__setattr__(
            self,
            "finger_offsets",
            tuple((str(f), _floats(v, 3, f"scaling.finger_offsets.{f}")) for f, v in offsets),
        )
        fs = self.finger_scales
        items = list(fs.items()) if isinstance(fs, Mapping) else list(fs)
        for finger, factor in items:
            if finger not in FINGERS:
                raise RetargetConfigError(
                    f"scaling.finger_scales: finger {finger!r} is invalid; "
                    f"valid: {choices(FINGERS)}"
                )
            _positive(factor, f"scaling.finger_scales.{finger}")
        object.__setattr__(self, "finger_scales", tuple((str(f), float(v)) for f, v in items))
        rot = np.asarray(self.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise RetargetConfigError(f"scaling.rotation must be 3x3, got {self.rotation!r}")
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise RetargetConfigError(
                f"scaling.rotation is not orthonormal (R R^T != I): {rot.tolist()}"
            )
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in r) for r in rot))
        object.__setattr__(self, "translation", _floats(self.translation, 3, "scaling.translation"))

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) rotation hand -> palm."""
        return np.array(self.rotation)

    def apply(self, points: ArrayLike) -> np.ndarray:
        """(..., 3) [m] hand-frame points -> (..., 3) [m] palm-frame points."""
        p = np.asarray(points, dtype=float)
        return (self.scale * p) @ self.matrix.T + np.array(self.translation)

    def invert(self, points: ArrayLike) -> np.ndarray:
        """(..., 3) [m] palm-frame points -> (..., 3) [m] hand-frame points."""
        p = np.asarray(points, dtype=float) - np.array(self.translation)
        return (p @ self.matrix) / self.scale

    def finger_factors(self, fingers: Sequence[str]) -> np.ndarray:
        """(k,) per-finger length factors (1 where not given), in ``fingers`` order."""
        table = dict(self.finger_scales)
        return np.array([table.get(f, 1.0) for f in fingers])

    def finger_shifts(self, fingers: Sequence[str]) -> np.ndarray:
        """(k, 3) [m] per-finger target offsets (0 where not given), in ``fingers`` order."""
        table = dict(self.finger_offsets)
        return np.array([table.get(f, (0.0, 0.0, 0.0)) for f in fingers], dtype=float)

    def fingertip_targets(self, keypoints: ArrayLike, fingers: Sequence[str]) -> np.ndarray:
        """(..., k, 3) [m] palm-frame fingertip targets from (..., 21, 3) [m] hand-frame
        keypoints: each tip is first moved along its finger, about the finger's base
        keypoint (thumb CMC, finger MCP), by ``finger_scales`` (robot finger length over
        scaled human finger length), then mapped by `apply`."""
        kp = np.asarray(keypoints, dtype=float)
        idx = [FINGERS.index(f) for f in fingers]
        tips = kp[..., [TIP_INDICES[i] for i in idx], :]
        bases = kp[..., [BASE_INDICES[i] for i in idx], :]
        factors = self.finger_factors(fingers)[:, None]
        return self.apply(bases + factors * (tips - bases)) + self.finger_shifts(fingers)

    def fingertips_to_hand(
        self, targets: ArrayLike, bases: ArrayLike, fingers: Sequence[str]
    ) -> np.ndarray:
        """Inverse of `fingertip_targets` for the tips: (k, 3) palm-frame targets and the
        (k, 3) hand-frame base keypoints -> (k, 3) hand-frame tip keypoints."""
        b = np.asarray(bases, dtype=float)
        factors = self.finger_factors(fingers)[:, None]
        shifted = np.asarray(targets, dtype=float) - self.finger_shifts(fingers)
        return b + (self.invert(shifted) - b) / factors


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
        _positive(self.min_distance, "collision.min_distance", allow_zero=True)
        _positive(self.detection_distance, "collision.detection_distance")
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
            _positive(getattr(self, name), f"ik.{name}")
        for name in ("posture_cost", "damping", "stall_step", "success_tolerance"):
            _positive(getattr(self, name), f"ik.{name}", allow_zero=True)
        if self.velocity_limit is not None:
            _positive(self.velocity_limit, "ik.velocity_limit")
        if self.tip_loss_delta is not None:
            _positive(self.tip_loss_delta, "ik.tip_loss_delta")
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
        _positive(self.penetration_tolerance, "safety.penetration_tolerance", allow_zero=True)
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
        _positive(self.min_cutoff, "filter.min_cutoff")
        _positive(self.beta, "filter.beta", allow_zero=True)
        _positive(self.d_cutoff, "filter.d_cutoff")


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
        _positive(self.enter, "pinch.enter")
        _positive(self.human_contact, "pinch.human_contact", allow_zero=True)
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
        _positive(self.closed_aperture, "gripper.closed_aperture", allow_zero=True)
        if self.open_aperture <= self.closed_aperture:
            raise RetargetConfigError(
                f"gripper.open_aperture ({self.open_aperture}) must exceed "
                f"closed_aperture ({self.closed_aperture})"
            )
        if int(self.table_points) < 3:
            raise RetargetConfigError(f"gripper.table_points must be >= 3, got {self.table_points}")


@dataclass(frozen=True)
class RetargetConfig:
    """Everything needed to retarget a human hand onto one robot.

    Attributes:
        name: Config name (``allegro_right``).
        robot: Where the model comes from.
        kind: ``hand`` or ``gripper``.
        display_name: Human-readable name.
        palm_body: Robot body whose frame the targets are expressed in.
        fingertips: Human fingertip -> robot site.
        scaling: Hand frame -> palm frame map with hand-size scale.
        joint_map: Joint-space map for the ``joint_map`` retargeter.
        freeze: Joints held fixed by the retargeters (name, value [rad]).
        couplings: Joint couplings the IK enforces.
        collision: Geom pairs the IK keeps apart.
        ik: Fingertip IK settings.
        safety: Output guarantees.
        filter: Optional jitter filter.
        gripper: Gripper settings (kind ``gripper`` only).
        pinch: Pinch preservation of the fingertip retargeter.
        default_method: Retargeter used when none is asked for.
        path: The YAML file this was read from ('' if built in code).
    """

    name: str
    robot: RobotSource
    kind: RobotKind = "hand"
    display_name: str = ""
    palm_body: str = ""
    fingertips: tuple[FingertipSpec, ...] = ()
    scaling: HandScaling = field(default_factory=HandScaling)
    joint_map: tuple[JointMapEntry, ...] = ()
    freeze: tuple[tuple[str, float], ...] = ()
    couplings: tuple[CouplingSpec, ...] = ()
    collision: CollisionGuard = field(default_factory=CollisionGuard)
    ik: IKSettings = field(default_factory=IKSettings)
    safety: SafetySettings = field(default_factory=SafetySettings)
    filter: FilterSettings = field(default_factory=FilterSettings)
    gripper: GripperSettings | None = None
    pinch: PinchSettings = field(default_factory=PinchSettings)
    default_method: Method = "fingertip"
    path: str = ""

    def __post_init__(self) -> None:
        if self.kind not in get_args(RobotKind):
            raise RetargetConfigError(
                f"kind {self.kind!r} is invalid; valid: {choices(get_args(RobotKind))}"
            )
        if self.default_method not in RETARGET_METHODS:
            raise RetargetConfigError(
                f"default_method {self.default_method!r} is invalid; "
                f"valid: {choices(RETARGET_METHODS)}"
            )
        fingers = [f.finger for f in self.fingertips]
        if len(set(fingers)) != len(fingers):
            raise RetargetConfigError(f"{self.name}: a finger is listed twice in {fingers}")
        if self.kind == "hand" and not self.fingertips:
            raise RetargetConfigError(f"{self.name}: a hand config needs fingertips")
        if self.kind == "gripper" and self.gripper is None:
            object.__setattr__(self, "gripper", GripperSettings())

    @property
    def fingers(self) -> tuple[Finger, ...]:
        """The human fingers this config uses, in config order."""
        return tuple(f.finger for f in self.fingertips)

    @property
    def tip_sites(self) -> tuple[str, ...]:
        """The robot fingertip sites, in `fingers` order."""
        return tuple(f.site for f in self.fingertips)

    @property
    def tip_keypoints(self) -> np.ndarray:
        """(k,) indices of the human tip keypoints, in `fingers` order."""
        return np.array([f.keypoint for f in self.fingertips], dtype=int)

    @property
    def freeze_dict(self) -> dict[str, float]:
        """The frozen joints as a dict."""
        return dict(self.freeze)

    def model_path(self) -> Path | None:
        """The model file (resolved against the config's folder), or None for Menagerie."""
        if self.robot.file is None:
            return None
        p = Path(os.path.expanduser(self.robot.file))
        if not p.is_absolute() and self.path:
            p = Path(self.path).parent / p
        return p

    def build_robot(self) -> RobotHand:
        """Load the robot, add the fingertip sites the model lacks, and validate every name.

        Raises:
            RobotModelError: The model cannot be loaded or compiled.
            RetargetConfigError: The config names a joint, body or site the model lacks
                (the message lists what exists).
        """
        sites = [SiteSpec(f.site, f.body, f.pos) for f in self.fingertips if f.body is not None]
        bodies_needed = {f.body for f in self.fingertips if f.body is not None}
        if self.robot.menagerie is not None:
            base = RobotHand.load(self.robot.menagerie, self.robot.side)
        else:
            path = self.model_path()
            if path is None:  # unreachable: RobotSource requires one of the two
                raise RetargetConfigError(f"{self._where()}: robot has neither menagerie nor file")
            base = RobotHand.from_file(path, side=self.robot.side, name=self.name)
        if self.collision.exclude_resting:
            base, _ = base.exclude_resting_contacts()
        missing = sorted(b for b in bodies_needed if b not in base.body_names)
        if missing:
            raise RetargetConfigError(
                f"{self._where()}: fingertip body {missing[0]!r} does not exist in "
                f"{base.source}; bodies: {choices(base.body_names)}"
            )
        try:
            robot = base.with_sites(sites)
        except RobotModelError as exc:
            raise RetargetConfigError(f"{self._where()}: {exc}") from None
        self.validate(robot)
        return robot

    def _where(self) -> str:
        return f"config {self.path or self.name}"

    def validate(self, robot: RobotHand) -> None:
        """Check every name of the config against ``robot``; the error lists what exists."""
        joints = set(robot.joint_names)
        bodies = set(robot.body_names) | {"world"}
        sites = set(robot.site_names)

        def need(kind: str, name: str, valid: set[str], where: str) -> None:
            if name not in valid:
                raise RetargetConfigError(
                    f"{self._where()}: {where} names {kind} {name!r}, which does not exist in "
                    f"{robot.source}; {kind}s: {choices(valid)}"
                )

        if self.palm_body:
            need("body", self.palm_body, bodies, "palm_body")
        for f in self.fingertips:
            need("site", f.site, sites, f"fingertips.{f.finger}")
        for e in self.joint_map:
            need("joint", e.robot, joints, f"joint_map ({e.human})")
        for name, _ in self.freeze:
            need("joint", name, joints, "freeze")
        for c in self.couplings:
            need("joint", c.joint, joints, "couplings")
            need("joint", c.follows, joints, "couplings")
        for b in self.collision.bodies:
            need("body", b, bodies, "collision.pairs")
        if self.gripper is not None and self.kind == "gripper":
            need("body", self.gripper.left_pad, bodies, "gripper.left_pad")
            need("body", self.gripper.right_pad, bodies, "gripper.right_pad")

    def replace(self, **changes: Any) -> RetargetConfig:
        """A copy with top-level fields replaced (configs are never mutated)."""
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------- loading
_SECTIONS: dict[str, type] = {
    "scaling": HandScaling,
    "collision": CollisionGuard,
    "ik": IKSettings,
    "safety": SafetySettings,
    "filter": FilterSettings,
    "gripper": GripperSettings,
    "pinch": PinchSettings,
}


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise RetargetConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    valid = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - valid)
    if unknown:
        raise RetargetConfigError(
            f"{where}: unknown key {unknown[0]!r}; valid keys: {choices(valid)}"
        )
    try:
        return cls(**data)
    except TypeError as exc:
        raise RetargetConfigError(f"{where}: {exc}") from None


def config_from_dict(data: Mapping[str, Any], path: str = "") -> RetargetConfig:
    """Build a `RetargetConfig` from parsed YAML (the schema of ``data/robots/*.yaml``)."""
    where = path or "config"
    if not isinstance(data, Mapping):
        raise RetargetConfigError(f"{where}: top level must be a mapping")
    d = dict(data)
    valid = {f.name for f in dataclasses.fields(RetargetConfig)} - {"path"}
    unknown = sorted(set(d) - valid)
    if unknown:
        raise RetargetConfigError(
            f"{where}: unknown key {unknown[0]!r}; valid keys: {choices(valid)}"
        )
    if "name" not in d or "robot" not in d:
        raise RetargetConfigError(f"{where}: 'name' and 'robot' are required")
    d["robot"] = _build(RobotSource, d["robot"], f"{where}: robot")
    tips = d.get("fingertips", {}) or {}
    if not isinstance(tips, Mapping):
        raise RetargetConfigError(f"{where}: fingertips must map finger -> {{site, body, pos}}")
    d["fingertips"] = tuple(
        _build(FingertipSpec, {"finger": finger, **(spec or {})}, f"{where}: fingertips.{finger}")
        for finger, spec in tips.items()
    )
    d["joint_map"] = tuple(
        _build(JointMapEntry, e, f"{where}: joint_map[{i}]")
        for i, e in enumerate(d.get("joint_map", []) or [])
    )
    d["couplings"] = tuple(
        _build(CouplingSpec, e, f"{where}: couplings[{i}]")
        for i, e in enumerate(d.get("couplings", []) or [])
    )
    freeze = d.get("freeze", {}) or {}
    if not isinstance(freeze, Mapping):
        raise RetargetConfigError(f"{where}: freeze must map joint -> value [rad]")
    d["freeze"] = tuple((str(k), float(v)) for k, v in freeze.items())
    for key, cls in _SECTIONS.items():
        if key in d and d[key] is not None:
            section = dict(d[key])
            if key == "collision":
                section["pairs"] = _pairs(section.get("pairs", []), where)
            if key == "scaling" and isinstance(section.get("finger_scales"), Mapping):
                section["finger_scales"] = tuple(section["finger_scales"].items())
            if key == "scaling" and isinstance(section.get("finger_offsets"), Mapping):
                section["finger_offsets"] = tuple(section["finger_offsets"].items())
            d[key] = _build(cls, section, f"{where}: {key}")
        elif key in d:
            del d[key]
    return RetargetConfig(**d, path=path)


def _pairs(raw: Any, where: str) -> tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]:
    out = []
    for i, pair in enumerate(raw or []):
        if not isinstance(pair, Sequence) or len(pair) != 2:
            raise RetargetConfigError(f"{where}: collision.pairs[{i}] must be [[bodies], [bodies]]")
        a, b = pair
        out.append((tuple(str(x) for x in a), tuple(str(x) for x in b)))
    return tuple(out)


def load_config(path: str | os.PathLike[str]) -> RetargetConfig:
    """Read a retarget config YAML file (``yaml.safe_load``) into a `RetargetConfig`."""
    p = Path(path)
    if not p.is_file():
        raise RetargetConfigError(f"retarget config not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise RetargetConfigError(f"retarget config {p}: invalid YAML: {exc}") from None
    return config_from_dict(data, str(p))


def shipped_configs() -> dict[str, Path]:
    """The shipped configs by name (file stem), from `CONFIG_DIR`."""
    if not CONFIG_DIR.is_dir():
        return {}
    return {p.stem: p for p in sorted(CONFIG_DIR.glob("*.yaml"))}


def known_robots() -> dict[str, tuple[str, ...]]:
    """Robot names the CLI knows, with their sides: ``{"allegro": ("left", "right"), ...}``.

    A config called ``<robot>_<side>.yaml`` gives robot ``<robot>`` that side; any other
    stem is a single-sided robot (``robotiq_2f85``).
    """
    out: dict[str, set[str]] = {}
    for stem in shipped_configs():
        robot, _, side = stem.rpartition("_")
        if side in ("right", "left") and robot:
            out.setdefault(robot, set()).add(side)
        else:
            out.setdefault(stem, set()).add("right")
    return {k: tuple(sorted(v)) for k, v in sorted(out.items())}


UNSUPPORTED: dict[tuple[str, str], str] = {}
"""Robot/side combinations of the shipped configs that are known not to work, with the
reason (none: the LEAP left hand, whose palm mesh is missing here, has no shipped config;
`handbridge.retarget.catalog` derives one from the model with the right palm mirrored)."""


def config_for(robot: str, side: Side = "right") -> RetargetConfig:
    """The shipped config of ``robot`` (a name from `known_robots`) and ``side``.

    Raises:
        RetargetConfigError: Unknown robot (lists the known ones) or side, or a known
            unsupported combination (says why).
    """
    known = known_robots()
    if (robot, side) in UNSUPPORTED:
        raise RetargetConfigError(f"robot {robot!r} side {side!r}: {UNSUPPORTED[robot, side]}")
    if robot not in known:
        raise RetargetConfigError(f"unknown robot {robot!r}; known robots: {choices(known)}")
    sides = known[robot]
    configs = shipped_configs()
    if robot in configs:
        return load_config(configs[robot])
    if side not in sides:
        raise RetargetConfigError(
            f"robot {robot!r} has no {side!r} config; sides: {choices(sides)}"
        )
    return load_config(configs[f"{robot}_{side}"])


__all__ = [
    "CONFIG_DIR",
    "UNSUPPORTED",
    "CollisionGuard",
    "CouplingSpec",
    "FilterKind",
    "FilterSettings",
    "FingertipSpec",
    "GripperSettings",
    "HandScaling",
    "IKSettings",
    "JointMapEntry",
    "Method",
    "PinchSettings",
    "RetargetConfig",
    "RobotSource",
    "SafetySettings",
    "config_for",
    "config_from_dict",
    "known_robots",
    "load_config",
    "shipped_configs",
]
