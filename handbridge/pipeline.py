"""The whole loop: source -> tracker -> human IK -> retargeter -> safety -> simulation -> sinks.

Every stage is a plain object behind a small `Protocol`, so any of them can be swapped
(a recording instead of a camera, another retargeter, no simulation):

| stage | protocol | method | value out |
|---|---|---|---|
| source | `handbridge.io.sources.FrameSource` | iteration | `StereoFrame` |
| tracker | `Tracker` | ``observe(frame)`` | `HandObservation` |
| human IK | `PoseSolver` | ``solve(observation)`` | `HandPose` or None |
| retargeter | `Retargeter` | ``retarget(keypoints (21, 3) or None, t, index)`` | `RobotCommand` |
| safety | `retarget.teleop_safety.TeleopSafety` | ``step(q or None, t)`` | safe targets |
| simulation | `Simulator` | ``step(command)`` | `SimState` |
| sinks | `Sink` | ``consume(result)`` | (`handbridge.io.sinks`, video, viewer) |

`Pipeline.run` yields one `FrameResult` per frame and keeps nothing else: the stage
timings go into fixed-size ring buffers (`StageTimes`), so memory stays flat however long
it runs. Each stage is timed per frame with `time.perf_counter` [s]; the latency of a
frame is from the moment the source delivered it to the moment its robot command (after
safety) exists.

`build_loop` builds the default stages by name; a stage object that lacks its method
raises `StageMissingError` naming it, never a stand-in.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, Self, TypeVar, runtime_checkable

import numpy as np

from handbridge.errors import ConfigError, choices
from handbridge.hand.joints import SIDES, Side
from handbridge.methods import MATCH_METHODS, MatchMethod, RetargetMethod
from handbridge.retarget.teleop_safety import (
    SafetyConfig,
    SafetyMode,
    TeleopSafety,
    WristDrive,
    pose7,
)
from handbridge.stereo.frame import StereoFrame

if TYPE_CHECKING:  # the value types only: importing the pipeline stays cheap
    from handbridge.hand.pose import HandPose
    from handbridge.retarget.command import RobotCommand
    from handbridge.retarget.robot import RobotHand
    from handbridge.sim.simulation import HandSimulation
    from handbridge.sim.state import SimState
    from handbridge.stereo.rig import StereoRig
    from handbridge.vision.observation import HandObservation

log = logging.getLogger(__name__)

STAGES: tuple[str, ...] = ("track", "ik", "retarget", "safety", "sim", "sinks")
"""Timed stages, in order (``wait`` is the time spent waiting for the source)."""


class StageMissingError(ConfigError):
    """A pipeline stage's code is not available in this installation."""


# --------------------------------------------------------------------------- protocols


@runtime_checkable
class Tracker(Protocol):
    """Perception: one stereo pair in, one hand observation out."""

    def observe(self, frame: StereoFrame) -> HandObservation:
        """The `HandObservation` of this frame (``has_hand`` False when lost)."""
        ...


@runtime_checkable
class PoseSolver(Protocol):
    """Human IK: an observation in, a hand pose (or None without a hand) out."""

    def solve(self, observation: HandObservation) -> HandPose | None:
        """The `HandPose`, or None when the observation holds no hand."""
        ...


@runtime_checkable
class Retargeter(Protocol):
    """Human keypoints (hand frame) to robot joint targets."""

    def retarget(
        self, keypoints: np.ndarray | None, t: float | None = None, index: int | None = None
    ) -> RobotCommand:
        """The `RobotCommand` for (21, 3) keypoints [m] in the hand frame at time ``t``
        [s] of frame ``index``; None means no hand: the last valid command, held."""
        ...


@runtime_checkable
class Simulator(Protocol):
    """The robot (simulated or real) that executes commands."""

    def step(self, command: Mapping[str, float] | None) -> SimState:
        """Apply joint targets by name [rad] (None: keep the targets) and advance one
        frame; the `SimState` after it."""
        ...


@runtime_checkable
class Sink(Protocol):
    """Anything that consumes frame results: recorder, bridge, video, scorer."""

    def consume(self, result: FrameResult) -> None:
        """Take one frame's result."""
        ...

    def close(self) -> None:
        """Finish (flush files, close sockets); idempotent.

        A sink may also have a ``stop_reason`` attribute: once it is a string (a viewer
        window closed by the user, say), `Pipeline.run` ends after that frame and the
        report's ``end_reason`` gives it.
        """
        ...


# --------------------------------------------------------------------------- values


@dataclass(frozen=True, eq=False)
class FrameResult:
    """Everything the pipeline made of one frame.

    Attributes:
        frame: the input pair (with the renderer's ground truth, if any).
        observation: the tracker's `HandObservation`.
        pose: the `HandPose`, None without a hand.
        raw_command: the retargeter's `RobotCommand` before safety (``held`` without a
            pose: the retargeter holds its last valid command).
        command: the command sent to the robot (after safety), None before the first
            command ever (the robot then keeps its start pose).
        state: the `SimState`, None without a simulation.
        safety: what the safety filter did ("tracking", "holding", "easing", "neutral").
        timings: stage -> seconds this frame [s] (keys from `STAGES` plus ``wait``;
            ``sim`` only with a simulator).
        latency: frame arrival to robot command [s].
        wrist: the wrist safety's `SafeWrist` (the robot root's pose and mode), None
            without a floating base driven by the wrist.
    """

    frame: StereoFrame
    observation: HandObservation
    pose: HandPose | None
    raw_command: RobotCommand
    command: RobotCommand | None
    state: SimState | None
    safety: SafetyMode
    timings: dict[str, float]
    latency: float
    wrist: Any = None

    @property
    def index(self) -> int:
        """The frame index."""
        return int(self.frame.index)

    @property
    def t(self) -> float:
        """The frame time [s]."""
        return float(self.frame.timestamp)


class StageTimes:
    """Per-stage times of the last ``capacity`` frames, in fixed memory.

    Args:
        capacity: frames kept per stage (older ones are overwritten).
    """

    def __init__(self, capacity: int = 8192):
        if capacity < 1:
            raise ConfigError(f"capacity must be >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self._data: dict[str, np.ndarray] = {}
        self._count: dict[str, int] = {}

    def add(self, stage: str, seconds: float) -> None:
        """Record one frame's time [s] of a stage."""
        buf = self._data.get(stage)
        if buf is None:
            buf = self._data[stage] = np.full(self.capacity, np.nan)
            self._count[stage] = 0
        buf[self._count[stage] % self.capacity] = seconds
        self._count[stage] += 1

    def stages(self) -> tuple[str, ...]:
        """Stages seen, in the order first recorded."""
        return tuple(self._data)

    def values(self, stage: str) -> np.ndarray:
        """The kept times [s] of a stage (unordered once the buffer has wrapped)."""
        n = min(self._count.get(stage, 0), self.capacity)
        return self._data[stage][:n].copy() if n else np.zeros(0)

    def summary(self, stage: str) -> StageSummary:
        """Median, p95, mean [s] of a stage over the kept frames."""
        v = self.values(stage)
        v = v[np.isfinite(v)]
        if not v.size:
            return StageSummary(stage, 0, math.nan, math.nan, math.nan)
        return StageSummary(
            stage,
            self._count[stage],
            float(np.median(v)),
            float(np.percentile(v, 95)),
            float(v.mean()),
        )


@dataclass(frozen=True)
class StageSummary:
    """Time statistics of one stage [s]."""

    stage: str
    frames: int
    median: float
    p95: float
    mean: float


@dataclass(frozen=True)
class PipelineReport:
    """What a run did: frames, tracking rate, stage times, why it stopped."""

    frames: int
    hand_frames: int
    """Frames with a hand pose."""
    commands: int
    """Frames whose command came from tracking (not held or eased)."""
    stages: tuple[StageSummary, ...]
    latency: StageSummary
    wall_time: float
    """Total time of the run [s]."""
    end_reason: str | None
    """Why the source stopped early (a camera unplugged, a video cut short), or None."""
    source_stats: dict[str, Any] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        """Frames per second of wall time."""
        return self.frames / self.wall_time if self.wall_time > 0 else math.nan


# --------------------------------------------------------------------------- pipeline


_R = TypeVar("_R")


def step_frames(
    source: Iterable[StereoFrame],
    step: Callable[[StereoFrame, float, float], _R],
    sinks: Iterable[Any],
    more: Callable[[], bool],
) -> Generator[_R, None, str | None]:
    """``step(frame, arrival, wait)`` for each frame of ``source`` while ``more()`` (no
    frame is read once it is false), yielding each result: ``arrival`` is when the frame
    came and ``wait`` how long it was waited for [s] (`time.perf_counter`). Stops when a
    sink gives a ``stop_reason`` (a closed viewer window), which it returns (None: the
    source ended or ``more()`` turned false)."""
    iterator = iter(source)
    while more():
        t_wait = time.perf_counter()
        try:
            frame = next(iterator)
        except StopIteration:
            return None
        arrival = time.perf_counter()
        yield step(frame, arrival, arrival - t_wait)
        reason = next((r for r in (getattr(k, "stop_reason", None) for k in sinks) if r), None)
        if reason is not None:
            return reason
    return None


def _revised(command: RobotCommand, q: np.ndarray, held: bool, index: int) -> RobotCommand:
    """A copy of a command with new targets, held flag and index (flags kept in step)."""
    changes: dict[str, Any] = {"q": q, "held": held, "index": index}
    flags = getattr(command, "flags", None)
    if flags is not None:
        rest = tuple(f for f in flags if f != "held")
        changes["flags"] = (*rest, "held") if held else rest
    if held:
        changes["success"] = False
    return dataclasses.replace(command, **changes)


class Pipeline:
    """Wires the stages and runs them frame by frame (see the module docstring).

    Args:
        source: iterable of `StereoFrame`s (closed at the end of `run` if it has close()).
        tracker: perception stage.
        ik: human IK stage (`handbridge.hand.stage.HandIK`).
        retargeter: keypoints -> `RobotCommand`.
        simulator: None to run without a simulation.
        sinks: consumers of every `FrameResult`, closed at the end of `run`.
        safety: `SafetyConfig` for the teleoperation safety filter, or None to send the
            retargeter's commands unfiltered (they are still within the joint limits).
        robot: the `RobotHand` (limits and neutral pose for the safety filter); needed
            when ``safety`` is given.
        capacity: frames of stage times kept for the report.
        wrist: a `handbridge.retarget.teleop_safety.WristFollower`: the human wrist drives
            the robot's floating base (its pose joins the command as ``base_pose``, timed with the
            safety stage); None: the base is not commanded.
        grasp: a `handbridge.sim.grasp.GraspController` that changes the safe command's
            finger targets while the human grasps (timed with the safety stage); None:
            the command goes as it is.
    """

    def __init__(
        self,
        source: Iterable[StereoFrame],
        tracker: Tracker,
        ik: PoseSolver,
        retargeter: Retargeter,
        simulator: Simulator | None = None,
        sinks: Sequence[Sink] = (),
        *,
        safety: SafetyConfig | None = SafetyConfig(),  # noqa: B008 (frozen, immutable)
        robot: RobotHand | None = None,
        capacity: int = 8192,
        wrist: Any = None,
        grasp: Any = None,
    ):
        for name, stage, method in (
            ("tracker", tracker, "observe"),
            ("ik", ik, "solve"),
            ("retargeter", retargeter, "retarget"),
        ):
            if not callable(getattr(stage, method, None)):
                raise StageMissingError(
                    f"the {name} stage {type(stage).__name__} has no {method}() method"
                )
        if safety is not None and robot is None:
            raise ConfigError("the safety filter needs the robot (its limits and neutral pose)")
        self.source = source
        self.tracker = tracker
        self.ik = ik
        self.retargeter = retargeter
        self.simulator = simulator
        self.sinks = tuple(sinks)
        self.safety_config = safety
        self.robot = robot
        self.wrist = wrist
        self.grasp = grasp
        self.times = StageTimes(capacity)
        self._safety: TeleopSafety | None = None
        self._safety_names: tuple[str, ...] = ()
        self._last_command: RobotCommand | None = None
        self._hand_frames = 0
        self._tracked_commands = 0
        self._frames = 0
        self._stop_reason: str | None = None

    def _keypoints(self, pose: HandPose) -> np.ndarray:
        model = self.ik.model(pose.side) if hasattr(self.ik, "model") else None
        if model is None:
            raise StageMissingError("the ik stage cannot give the hand model for keypoints")
        return np.asarray(model.forward_hand(pose.angles))

    def _make_safety(self, command: RobotCommand) -> TeleopSafety:
        robot = self.robot
        if robot is None:  # refused by __init__; kept for the type checker
            raise ConfigError("the safety filter needs the robot (its limits and neutral pose)")
        names = tuple(command.joint_names)
        idx = robot.joint_indices(names)
        limits = np.asarray(robot.limits)[idx]
        neutral = np.asarray(robot.neutral())[idx]
        self._safety_names = names
        return TeleopSafety(limits, neutral, self.safety_config)

    def _apply_safety(
        self, raw: RobotCommand | None, t: float, index: int
    ) -> tuple[RobotCommand | None, SafetyMode]:
        template = raw if raw is not None else self._last_command
        if template is None:
            return None, "neutral"
        if self.safety_config is None:
            if raw is None or raw.held:
                return _revised(template, template.q, True, index), "holding"
            return raw, "tracking"
        if self._safety is None:
            self._safety = self._make_safety(template)
        if tuple(template.joint_names) != self._safety_names:
            raise ConfigError("the retargeter changed its joint names mid-run")
        valid = raw if raw is not None and not raw.held else None
        out = self._safety.step(valid.q if valid is not None else None, t)
        if valid is not None and not out.limited and np.array_equal(out.q, valid.q):
            return valid, out.mode
        return _revised(template, out.q, out.mode != "tracking", index), out.mode

    def step(self, frame: StereoFrame, arrival: float, wait: float = 0.0) -> FrameResult:
        """Run every stage on one frame that arrived at ``arrival`` (perf_counter) [s]."""
        clock = time.perf_counter
        timings = {"wait": wait}
        t0 = clock()
        observation = self.tracker.observe(frame.without_truth())
        t1 = clock()
        tracked = getattr(self.tracker, "model", None)
        if tracked is not None and hasattr(self.ik, "set_model"):
            self.ik.set_model(tracked)  # the tracker may rescale its model to the hand
        pose = self.ik.solve(observation)
        t2 = clock()
        keypoints = self._keypoints(pose) if pose is not None else None
        raw = self.retargeter.retarget(keypoints, frame.timestamp, frame.index)
        t3 = clock()
        command, mode = self._apply_safety(raw, frame.timestamp, frame.index)
        if self.grasp is not None:
            angles = None if pose is None else pose.angles
            command = self.grasp.adjust(command, angles, frame.timestamp)
        wrist = None
        if self.wrist is not None and command is not None:
            wrist = self.wrist.step(None if pose is None else pose.wrist_pose, frame.timestamp)
            if self.grasp is not None:  # the palm closes on a held object
                wrist = wrist._replace(pose=self.grasp.base_target(wrist.pose))
            command = dataclasses.replace(command, base_pose=pose7(wrist.pose))
        t4 = clock()
        latency = t4 - arrival
        state = None
        if self.simulator is not None:
            if wrist is not None:
                self.simulator.set_base_target(wrist.pose)  # type: ignore[attr-defined]
            state = self.simulator.step(command.as_dict() if command is not None else None)
        t5 = clock()
        timings.update(track=t1 - t0, ik=t2 - t1, retarget=t3 - t2, safety=t4 - t3)
        if self.simulator is not None:
            timings["sim"] = t5 - t4
        result = FrameResult(
            frame, observation, pose, raw, command, state, mode, timings, latency, wrist
        )
        for sink in self.sinks:
            sink.consume(result)
        timings["sinks"] = clock() - t5
        for stage, seconds in timings.items():
            self.times.add(stage, seconds)
        self.times.add("latency", latency)
        if command is not None:
            self._last_command = command
        self._frames += 1
        self._hand_frames += pose is not None
        self._tracked_commands += mode == "tracking" and raw is not None
        return result

    def run(self, max_frames: int | None = None) -> Iterator[FrameResult]:
        """Run until the source ends (or ``max_frames``), yielding each frame's result.

        Sinks and the source are closed at the end, also on an error or when the caller
        stops iterating early, so a recorder keeps everything up to the last frame.
        """
        if max_frames is not None and max_frames < 0:
            raise ConfigError(f"max_frames must be >= 0, got {max_frames!r}")
        self._start = time.perf_counter()

        def more() -> bool:
            return max_frames is None or self._frames < max_frames

        try:
            self._stop_reason = yield from step_frames(self.source, self.step, self.sinks, more)
        finally:
            self._wall = time.perf_counter() - self._start
            self.close()

    def close(self) -> None:
        """Close the sinks and the source (each once; errors of one do not skip others)."""
        errors: list[BaseException] = []
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as exc:  # close the rest, then re-raise the first
                errors.append(exc)
        close = getattr(self.source, "close", None)
        if callable(close):
            close()
        if errors:
            raise errors[0]

    def run_all(self, max_frames: int | None = None) -> PipelineReport:
        """Run to the end without keeping results; the report."""
        for _ in self.run(max_frames):
            pass
        return self.report()

    def report(self) -> PipelineReport:
        """Statistics of the frames run so far."""
        stages = tuple(self.times.summary(s) for s in ("wait", *STAGES) if s in self.times.stages())
        stats: dict[str, Any] = {}
        source_stats = getattr(self.source, "stats", None)
        if source_stats is not None and dataclasses.is_dataclass(source_stats):
            stats = dataclasses.asdict(source_stats)  # type: ignore[arg-type]
        return PipelineReport(
            frames=self._frames,
            hand_frames=self._hand_frames,
            commands=self._tracked_commands,
            stages=stages,
            latency=self.times.summary("latency"),
            wall_time=getattr(self, "_wall", time.perf_counter() - getattr(self, "_start", 0.0)),
            end_reason=self._stop_reason or getattr(self.source, "end_reason", None),
            source_stats=stats,
        )


# --------------------------------------------------------------------------- building


class LoopRecord:
    """What a loop config dataclass (`LoopConfig`, the two-hand
    `handbridge.pipeline_bimanual.BimanualLoopConfig`) shares: its record in captures."""

    RECORD_NAME: ClassVar[str]
    """What its record is called in error messages ("loop config")."""

    def to_record(self) -> dict[str, Any]:
        """JSON-able dict (stored in captures so a replay rebuilds the same loop)."""
        return loop_record(self)

    @classmethod
    def from_record(cls, record: Any) -> Self:
        """Inverse of `to_record`; validates types and values (names by the stages later).

        Raises:
            ConfigError: not such a record, unknown keys, wrong types.
        """
        data = loop_fields_from_record(cls, record, cls.RECORD_NAME)
        return cls(**cls._own_fields(data))

    @classmethod
    def _own_fields(cls, data: dict[str, Any]) -> dict[str, Any]:
        """``data`` (the fields `loop_fields_from_record` read) with the fields only this
        config has read too."""
        return data


@dataclass(frozen=True)
class LoopConfig(LoopRecord):
    """Which stages the default loop is built from (all by name, validated by the stages)."""

    RECORD_NAME: ClassVar[str] = "loop config"

    robot: str = "allegro"
    """Robot name of a shipped retarget config (``allegro``, ``shadow``, ``leap``,
    ``robotiq_2f85``; see `handbridge.retarget.registry.known_robots`)."""
    side: Side = "right"
    """``"right"`` or ``"left"`` hand (human and robot)."""
    method: MatchMethod = "dtw"
    """Stereo contour matching of the tracker, ``"dtw"`` or ``"icp"``."""
    retarget: RetargetMethod | None = None
    """Retargeting method (``"fingertip"``, ``"joint_map"``, ``"gripper"``); None: the robot
    config's default."""
    scene: str = "empty"
    """Simulation scene name (see `handbridge.sim.SCENES`)."""
    hand_length: float = 0.18
    """The human hand's length, wrist to middle fingertip [m] (with ``estimate_size``: where the
    online estimate starts)."""
    simulate: bool = True
    """Build the MuJoCo simulation."""
    safety: SafetyConfig | None = field(default_factory=SafetyConfig)
    """Teleoperation safety limits; None turns the filter off."""
    detector: str = "none"
    """The learned keypoint detector fused with the tracker: ``"auto"`` (when installed),
    ``"mediapipe"`` (required) or ``"none"`` (the default here, so a capture recorded before the
    detector existed replays as it was recorded)."""
    base: str = "auto"
    """The robot base, ``"auto"`` (floating in scenes with an object), ``"fixed"`` or
    ``"floating"`` (`handbridge.sim.SimConfig.base`)."""
    wrist: WristDrive = field(default_factory=WristDrive)
    """How the human wrist drives a floating base (map, limits, clutch)."""
    object_pose: tuple[float, ...] | None = None
    """(7,) the object's start pose in the simulation (position [m] + quaternion); None: the
    scene's."""
    frame_time: float | None = None
    """Simulated time per frame [s]; None: the simulation's default (1/30)."""
    finger_scales: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)
    """(5,) the hand's per-finger link-length factors (thumb..little,
    `handbridge.hand.HandProfile.finger_scales`; 1: the anthropometric model)."""
    estimate_size: bool = False
    """Measure the hand's length online and track with it
    (`handbridge.vision.TrackerConfig.estimate_size`); the IK follows the tracker's model."""
    grasp: bool = True
    """With a floating base and an object, the grasp controller (`handbridge.sim.grasp`) closes
    and squeezes the robot's fingers on the object while the human grasps (it senses the robot's
    contacts and joints only)."""

    def __post_init__(self) -> None:
        from handbridge.vision.detector.factory import check_detector_name

        check_detector_name(self.detector)
        if self.base not in ("auto", "fixed", "floating"):
            raise ConfigError(f"base {self.base!r} unknown; valid: 'auto', 'fixed', 'floating'")
        if self.side not in SIDES:
            raise ConfigError(f"side {self.side!r} unknown; valid: {choices(SIDES)}")
        if self.method not in MATCH_METHODS:
            raise ConfigError(f"method {self.method!r} unknown; valid: {choices(MATCH_METHODS)}")
        if not (math.isfinite(self.hand_length) and 0.1 <= self.hand_length <= 0.3):
            raise ConfigError(f"hand_length must be in [0.1, 0.3] m, got {self.hand_length!r}")
        self.profile()  # validates finger_scales
        if not isinstance(self.estimate_size, bool):
            raise ConfigError(f"estimate_size must be a bool, got {self.estimate_size!r}")

    def profile(self) -> Any:
        """The human hand's `HandProfile` (side, hand length, finger scales)."""
        from handbridge.hand.profile import HandProfile

        return HandProfile(
            side=self.side,
            hand_length=self.hand_length,
            finger_scales=tuple(self.finger_scales),  # type: ignore[arg-type]
        )

    @classmethod
    def _own_fields(cls, data: dict[str, Any]) -> dict[str, Any]:
        if data.get("object_pose") is not None:
            data["object_pose"] = tuple(float(v) for v in data["object_pose"])
        if "finger_scales" in data:
            scales = data["finger_scales"]
            if not isinstance(scales, list | tuple):
                raise ConfigError(f"loop config finger_scales must be a list, got {scales!r}")
            data["finger_scales"] = tuple(scales)
        return data


def loop_record(config: Any) -> dict[str, Any]:
    """A loop config dataclass (`LoopConfig`, `BimanualLoopConfig`) as a JSON-able dict:
    its fields, the wrist drive by `WristDrive.to_record`."""
    out = dataclasses.asdict(config)
    out["wrist"] = config.wrist.to_record()
    return out


def loop_fields_from_record(cls: type, record: Any, what: str) -> dict[str, Any]:
    """The fields of a loop config dataclass ``cls`` (`LoopConfig`, the two-hand
    `handbridge.pipeline_bimanual.BimanualLoopConfig`) read from its ``to_record`` dict:
    unknown keys refused, names must be strings, the safety settings numbers, the wrist
    drive read by `WristDrive.from_record`, the hand length and flags coerced; the fields
    only one config has are left to its ``from_record``.

    Raises:
        ConfigError: not a JSON object, unknown keys, wrong types (``what`` names the
            record, e.g. "loop config").
    """
    if not isinstance(record, dict):
        raise ConfigError(f"{what} must be a JSON object, got {type(record).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(record) - known)
    if unknown:
        raise ConfigError(f"{what} has unknown keys {unknown}; valid: {sorted(known)}")
    data = dict(record)
    for key in ("robot", "side", "method", "scene", "detector"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"{what} {key} must be a string, got {data[key]!r}")
    for key in ("retarget", "robot_left"):  # names that may be None
        if data.get(key) is not None and not isinstance(data[key], str):
            raise ConfigError(f"{what} {key} must be a string, got {data[key]!r}")
    safety = data.get("safety")
    if safety is not None:
        if not isinstance(safety, dict) or not set(safety) <= {
            f.name for f in dataclasses.fields(SafetyConfig)
        }:
            raise ConfigError(f"{what} safety is malformed: {safety!r:.80}")
        if not all(isinstance(v, int | float) for v in safety.values()):
            raise ConfigError(f"{what} safety values must be numbers")
        data["safety"] = SafetyConfig(**safety)
    if "hand_length" in data:
        data["hand_length"] = float(data["hand_length"])
    if "wrist" in data:
        data["wrist"] = WristDrive.from_record(data["wrist"])
    for key in ("simulate", "estimate_size", "grasp"):
        if key in data:
            data[key] = bool(data[key])
    return data


class Loop:
    """The default stages, built by `build_loop`; `pipeline` wires them to a source.

    Attributes:
        config: what was built.
        rig: the `StereoRig` of the cameras.
        hand_model: the human `HandModel` (tracker geometry and IK).
        tracker: `handbridge.vision.HandTracker`.
        ik: `handbridge.hand.stage.HandIK`.
        retarget_config: the robot's `RetargetConfig`.
        robot: the `RobotHand`.
        retargeter: the retargeter.
        simulation: the `HandSimulation`, or None.
    """

    def __init__(self, config: LoopConfig, rig: StereoRig | None = None):
        # Stage imports are local: importing the pipeline stays cheap (no mujoco, cv2).
        from handbridge.hand import HandModel
        from handbridge.retarget.registry import config_for
        from handbridge.stereo import default_rig

        self.config = config
        self.rig = default_rig() if rig is None else rig
        self.hand_model: HandModel = config.profile().model()
        self.retarget_config = config_for(config.robot, config.side)
        self.robot = self.retarget_config.build_robot()
        self._build_stages()

    def fresh(self) -> Loop:
        """A new loop of the same config whose stages start from nothing, as a new
        `build_loop` would give, sharing this one's immutable parts (rig, hand model,
        robot config, compiled robot) instead of loading and compiling them again (about
        30 ms of CPU for an Allegro loop: what a batch worker would otherwise pay per
        item)."""
        loop = copy.copy(self)
        loop._build_stages()
        return loop

    def _build_stages(self) -> None:
        """The stateful stages (tracker, IK, retargeter, simulation) from the parts."""
        from handbridge.hand.stage import HandIK
        from handbridge.retarget.retargeter import build_retargeter
        from handbridge.vision.detector import make_detector
        from handbridge.vision.tracker import HandTracker, TrackerConfig

        config = self.config
        self.tracker = HandTracker(
            self.rig,
            TrackerConfig(
                method=config.method,
                side=config.side,
                hand_length=config.hand_length,
                estimate_size=config.estimate_size,
            ),
            model=self.hand_model,
            detector=make_detector(config.detector),
        )
        self.ik = HandIK(self.hand_model)
        self.retargeter = build_retargeter(self.retarget_config, config.retarget, self.robot)
        self.simulation: HandSimulation | None = None
        self.wrist: Any = None
        self.grasp: Any = None
        if config.simulate:
            from handbridge.sim import HandSimulation, SimConfig

            sim = SimConfig(base=config.base, object_pose=config.object_pose)  # type: ignore[arg-type]
            if config.frame_time is not None:
                sim = dataclasses.replace(sim, frame_time=config.frame_time)
            self.simulation = HandSimulation(self.robot, config.scene, sim)
            if self.simulation.floating and config.wrist.follow:
                self.wrist = self.wrist_follower(self.simulation.base_pose())
            if config.grasp and self.simulation.floating and np.any(self.simulation.object_geoms):
                from handbridge.sim.grasp import GraspController

                self.grasp = GraspController(
                    self.simulation,
                    self.retarget_config,
                    tuple(self.retargeter.joint_names),
                    guard=getattr(self.retargeter, "guard", None),
                    retargeter=self.retargeter,
                )

    def wrist_follower(self, start: Any) -> Any:
        """A `WristFollower` for this robot starting at ``start`` ((7,) or (4, 4) root pose)."""
        from handbridge.retarget.teleop_safety import WristFollower
        from handbridge.retarget.workspace import wrist_mapper
        from handbridge.sim.base import matrix_from_pose7

        pose = np.asarray(start, dtype=float)
        pose = matrix_from_pose7(pose) if pose.shape == (7,) else pose
        mapper = wrist_mapper(self.config.wrist.workspace, self.retarget_config, self.robot)
        drive = self.config.wrist
        return WristFollower(mapper, pose, drive.limits, drive.clutch)

    def pipeline(
        self, source: Iterable[StereoFrame], sinks: Sequence[Sink] = (), **kw: Any
    ) -> Pipeline:
        """A `Pipeline` of these stages on ``source``."""
        return Pipeline(
            source,
            self.tracker,
            self.ik,
            self.retargeter,
            self.simulation,
            sinks,
            safety=self.config.safety,
            robot=self.robot,
            wrist=self.wrist,
            grasp=self.grasp,
            **kw,
        )

    def metadata(self) -> dict[str, Any]:
        """What a capture stores to rebuild this loop: robot, side, loop config, rig."""
        return {
            "robot": self.retarget_config.name,
            "robot_model": getattr(self.retarget_config.robot, "menagerie", None) or "",
            "side": self.config.side,
            "loop": self.config.to_record(),
            "rig": self.rig.to_record(),
        }

    def close(self) -> None:
        """Release the simulation's renderers."""
        if self.simulation is not None:
            self.simulation.close()


def build_loop(config: LoopConfig | None = None, rig: StereoRig | None = None) -> Loop:
    """Build the default stages (tracker, IK, retargeter, simulation) for ``config``.

    Raises:
        StageMissingError: a stage's code is not installed (names the stage).
        HandbridgeError: a bad robot, side, method or scene (the stage names the valid ones).
    """
    return Loop(config or LoopConfig(), rig)


def use_checkout_models() -> Path | None:
    """Point ``MENAGERIE_ROOT`` at the checkout's ``../shared/menagerie`` if it is unset.

    Robot models otherwise download on first use (`mujoco_menagerie`); a checkout beside
    the shared resources (CI, this project's machines) then runs offline. Entry points
    (the CLI, examples, benchmarks) call it; the library never does on its own.

    Returns:
        The robot model tree in use, or None when none is set or found.
    """
    current = os.environ.get("MENAGERIE_ROOT")
    if current:
        return Path(current)
    local = Path(__file__).resolve().parents[2] / "shared" / "menagerie"
    if local.is_dir():
        os.environ["MENAGERIE_ROOT"] = str(local)
        return local
    return None


__all__ = [
    "STAGES",
    "FrameResult",
    "Loop",
    "LoopConfig",
    "Pipeline",
    "PipelineReport",
    "PoseSolver",
    "Retargeter",
    "Simulator",
    "Sink",
    "StageMissingError",
    "StageSummary",
    "StageTimes",
    "Tracker",
    "build_loop",
    "use_checkout_models",
]
