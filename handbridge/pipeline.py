"""The whole loop: source -> tracker -> human IK -> retargeter -> safety -> simulation -> sinks.

Every stage is a plain object behind a small `Protocol`, so any of them can be swapped
(a recording instead of a camera, another retargeter, no simulation):

| stage | protocol | method | value out |
|---|---|---|---|
| source | `handbridge.io.sources.FrameSource` | iteration | `StereoFrame` |
| tracker | `Tracker` | ``observe(frame)`` | `HandObservation` |
| human IK | `PoseSolver` | ``solve(observation)`` | `HandPose` or None |
| retargeter | `Retargeter` | ``retarget(keypoints (21, 3), hand frame [m])`` | `RobotCommand` |
| safety | `handbridge.io.safety.TeleopSafety` | ``step(q or None, t)`` | safe targets |
| simulation | `Simulator` | ``step(command)`` | `SimState` |
| sinks | `Sink` | ``consume(result)`` | (recorder, bridge, video, scorer...) |

`Pipeline.run` yields one `FrameResult` per frame and keeps nothing else: the stage
timings go into fixed-size ring buffers (`StageTimes`), so memory stays flat however long
it runs. Each stage is timed per frame with `time.perf_counter` [s]; the latency of a
frame is from the moment the source delivered it to the moment its robot command (after
safety) exists.

`build_stages` builds the default stages by name; a stage whose code is missing raises
`StageMissingError` naming it, never a stand-in.
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
import math
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from handbridge.errors import ConfigError
from handbridge.io.safety import SafetyConfig, SafetyMode, TeleopSafety
from handbridge.stereo.frame import StereoFrame

log = logging.getLogger(__name__)

STAGES: tuple[str, ...] = ("track", "ik", "retarget", "safety", "sim", "sinks")
"""Timed stages, in order (``wait`` is the time spent waiting for the source)."""


class StageMissingError(ConfigError):
    """A pipeline stage's code is not available in this installation."""


# --------------------------------------------------------------------------- protocols


@runtime_checkable
class Tracker(Protocol):
    """Perception: one stereo pair in, one hand observation out."""

    def observe(self, frame: StereoFrame) -> Any:
        """The `HandObservation` of this frame (``has_hand`` False when lost)."""
        ...


@runtime_checkable
class PoseSolver(Protocol):
    """Human IK: an observation in, a hand pose (or None without a hand) out."""

    def solve(self, observation: Any) -> Any:
        """The `HandPose`, or None when the observation holds no hand."""
        ...


@runtime_checkable
class Retargeter(Protocol):
    """Human keypoints (hand frame) to robot joint targets."""

    def retarget(self, keypoints: np.ndarray) -> Any:
        """The `RobotCommand` for (21, 3) keypoints [m] in the hand frame."""
        ...


@runtime_checkable
class Simulator(Protocol):
    """The robot (simulated or real) that executes commands."""

    def step(self, command: Any) -> Any:
        """Apply a command (None: keep the targets) and advance one frame; a `SimState`."""
        ...


@runtime_checkable
class Sink(Protocol):
    """Anything that consumes frame results: recorder, bridge, video, scorer."""

    def consume(self, result: FrameResult) -> None:
        """Take one frame's result."""
        ...

    def close(self) -> None:
        """Finish (flush files, close sockets); idempotent."""
        ...


# --------------------------------------------------------------------------- values


@dataclass(frozen=True, eq=False)
class FrameResult:
    """Everything the pipeline made of one frame.

    Attributes:
        frame: the input pair (with the renderer's ground truth, if any).
        observation: the tracker's `HandObservation`.
        pose: the `HandPose`, None without a hand.
        raw_command: the retargeter's `RobotCommand` before safety, None without a pose.
        command: the command sent to the robot (after safety), None before the first
            command ever (the robot then keeps its start pose).
        state: the `SimState`, None without a simulation.
        safety: what the safety filter did ("tracking", "holding", "easing", "neutral").
        timings: stage -> seconds this frame [s] (keys from `STAGES` plus ``wait``).
        latency: frame arrival to robot command [s].
    """

    frame: StereoFrame
    observation: Any
    pose: Any
    raw_command: Any
    command: Any
    state: Any
    safety: SafetyMode
    timings: dict[str, float]
    latency: float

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


# --------------------------------------------------------------------------- stages


class HandIK:
    """The human IK stage: `HandModel.inverse` on the observed tips and palm.

    A tip not seen this frame (and never predicted: NaN) is taken from the previous pose,
    moved with the palm; with no previous pose, from the neutral pose. The previous pose
    also picks among equivalent IK roots, which keeps the angles continuous.

    Args:
        model: the `HandModel` (its side is used for observations of that side; the
            mirror for the other side).
    """

    def __init__(self, model: Any):
        self._models = {
            model.side: model,
            ("left" if model.side == "right" else "right"): model.mirror(),
        }
        self._previous: dict[str, Any] = {}

    def reset(self) -> None:
        """Forget the previous poses."""
        self._previous.clear()

    def model(self, side: str) -> Any:
        """The hand model used for a side."""
        return self._models[side]

    def solve(self, observation: Any) -> Any:
        """The `HandPose` of an observation, or None when it holds no hand."""
        if not observation.has_hand:
            return None
        palm = np.asarray(observation.palm_pose, dtype=float)
        if not np.isfinite(palm).all():
            return None
        side = observation.side
        model = self._models[side]
        tips = np.array(observation.tips, dtype=float)
        missing = ~np.isfinite(tips).all(axis=1)
        previous = self._previous.get(side)
        if missing.all():
            return None
        if missing.any():
            angles = previous.angles if previous is not None else model.neutral_pose().angles
            hand_tips = model.forward_hand(angles)[[4, 8, 12, 16, 20]]
            tips[missing] = hand_tips[missing] @ palm[:3, :3].T + palm[:3, 3]
        pose = model.inverse(tips, palm, previous=previous)
        self._previous[side] = pose
        return pose


# --------------------------------------------------------------------------- pipeline


class Pipeline:
    """Wires the stages and runs them frame by frame (see the module docstring).

    Args:
        source: iterable of `StereoFrame`s (closed at the end of `run` if it has close()).
        tracker: perception stage.
        ik: human IK stage (`HandIK`).
        retargeter: keypoints -> `RobotCommand`.
        simulator: None to run without a simulation.
        sinks: consumers of every `FrameResult`, closed at the end of `run`.
        safety: `SafetyConfig` for the teleoperation safety filter, or None to send the
            retargeter's commands unfiltered (they are still within the joint limits).
        robot: the `RobotHand` (limits and neutral pose for the safety filter); needed
            when ``safety`` is given.
        capacity: frames of stage times kept for the report.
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
        robot: Any = None,
        capacity: int = 8192,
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
        self.times = StageTimes(capacity)
        self._safety: TeleopSafety | None = None
        self._safety_names: tuple[str, ...] = ()
        self._last_command: Any = None
        self._hand_frames = 0
        self._tracked_commands = 0
        self._frames = 0

    def _keypoints(self, pose: Any) -> np.ndarray:
        model = self.ik.model(pose.side) if hasattr(self.ik, "model") else None
        if model is None:
            raise StageMissingError("the ik stage cannot give the hand model for keypoints")
        return np.asarray(model.forward_hand(pose.angles))

    def _make_safety(self, command: Any) -> TeleopSafety:
        names = tuple(command.joint_names)
        idx = self.robot.joint_indices(names)
        limits = np.asarray(self.robot.limits)[idx]
        neutral = np.asarray(self.robot.neutral())[idx]
        self._safety_names = names
        return TeleopSafety(limits, neutral, self.safety_config)

    def _apply_safety(self, raw: Any, t: float, index: int) -> tuple[Any, SafetyMode]:
        template = raw if raw is not None else self._last_command
        if template is None:
            return None, "neutral"
        if self.safety_config is None:
            if raw is None or raw.held:
                return dataclasses.replace(template, held=True, index=index), "holding"
            return raw, "tracking"
        if self._safety is None:
            self._safety = self._make_safety(template)
        if tuple(template.joint_names) != self._safety_names:
            raise ConfigError("the retargeter changed its joint names mid-run")
        valid = raw is not None and not raw.held
        out = self._safety.step(raw.q if valid else None, t)
        if valid and not out.limited and np.array_equal(out.q, raw.q):
            return raw, out.mode
        return (
            dataclasses.replace(template, q=out.q, held=out.mode != "tracking", index=index),
            out.mode,
        )

    def step(self, frame: StereoFrame, arrival: float, wait: float = 0.0) -> FrameResult:
        """Run every stage on one frame that arrived at ``arrival`` (perf_counter) [s]."""
        clock = time.perf_counter
        timings = {"wait": wait}
        t0 = clock()
        observation = self.tracker.observe(frame.without_truth())
        t1 = clock()
        pose = self.ik.solve(observation)
        t2 = clock()
        raw = None
        if pose is not None:
            raw = self.retargeter.retarget(self._keypoints(pose))
            if getattr(raw, "index", frame.index) != frame.index:
                raw = dataclasses.replace(raw, index=frame.index)
        t3 = clock()
        command, mode = self._apply_safety(raw, frame.timestamp, frame.index)
        t4 = clock()
        latency = t4 - arrival
        state = None
        if self.simulator is not None:
            state = self.simulator.step(command.as_dict() if command is not None else None)
        t5 = clock()
        timings.update(track=t1 - t0, ik=t2 - t1, retarget=t3 - t2, safety=t4 - t3, sim=t5 - t4)
        result = FrameResult(frame, observation, pose, raw, command, state, mode, timings, latency)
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
        iterator = iter(self.source)
        try:
            while max_frames is None or self._frames < max_frames:
                t_wait = time.perf_counter()
                try:
                    frame = next(iterator)
                except StopIteration:
                    break
                arrival = time.perf_counter()
                yield self.step(frame, arrival, arrival - t_wait)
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
            end_reason=getattr(self.source, "end_reason", None),
            source_stats=stats,
        )


# --------------------------------------------------------------------------- sinks


class CaptureSink:
    """Writes every frame result into a capture (`handbridge.io.recorder.CaptureWriter`).

    Per frame: both camera images (unless the writer's config turns them off), the
    observation, the pose (when there is one), the command sent to the robot, the
    simulation state, and a ``/pipeline/frame`` record of timings [s], latency [s] and
    the safety mode. Closing the sink closes the writer (summary and footer).
    """

    def __init__(self, writer: Any):
        self.writer = writer

    def consume(self, result: FrameResult) -> None:
        from handbridge.io import recorder as rec

        w, t, i = self.writer, result.t, result.index
        w.write_frame(result.frame)
        if result.observation is not None:
            w.write_value(rec.TOPIC_OBSERVATION, result.observation, t, i)
        if result.pose is not None:
            w.write_value(rec.TOPIC_POSE, result.pose, t, i)
        if result.command is not None:
            w.write_value(rec.TOPIC_COMMAND, result.command, t, i)
        if result.state is not None:
            w.write_value(rec.TOPIC_STATE, result.state, t, i)
        w.write_record(
            rec.TOPIC_FRAME,
            {
                "index": i,
                "t": t,
                "has_hand": result.pose is not None,
                "safety": result.safety,
                "latency": result.latency,
                "timings": dict(result.timings),
            },
            t,
            i,
        )

    def close(self) -> None:
        self.writer.close()


class PublisherSink:
    """Publishes poses and commands on the network bridge (`handbridge.io.bridge`).

    A frame with a command publishes it (kind "command"); with a pose, the pose too; a
    frame with neither publishes a heartbeat, so subscribers can tell a lost hand from a
    dead link.
    """

    def __init__(self, publisher: Any, *, poses: bool = True):
        self.publisher = publisher
        self.poses = poses

    def consume(self, result: FrameResult) -> None:
        p, t, i = self.publisher, result.t, result.index
        if self.poses and result.pose is not None:
            p.publish("pose", result.pose, t, i)
        if result.command is not None:
            p.publish("command", result.command, t, i)
        elif result.pose is None:
            p.publish("heartbeat", {}, t, i)

    def close(self) -> None:
        self.publisher.close()


# --------------------------------------------------------------------------- building


def require(module: str, name: str, stage: str) -> Any:
    """``module.name``, or `StageMissingError` saying which stage is not available."""
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise StageMissingError(
            f"the {stage} stage is not available: {module}.{name} cannot be imported ({exc})"
        ) from None


__all__ = [
    "STAGES",
    "CaptureSink",
    "FrameResult",
    "HandIK",
    "Pipeline",
    "PipelineReport",
    "PoseSolver",
    "PublisherSink",
    "Retargeter",
    "Simulator",
    "Sink",
    "StageMissingError",
    "StageSummary",
    "StageTimes",
    "Tracker",
    "require",
]
