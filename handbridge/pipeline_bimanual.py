"""The loop of two hands: source -> two-hand tracker -> IK per hand -> robot pair -> sim.

Per frame, `BimanualPipeline.step`:

1. `handbridge.vision.bimanual.BimanualTracker.observe` gives one `HandObservation` per
   hand (hand 0 the user's LEFT hand, identities kept by the tracker);
2. `HandIK` solves each hand that is there (its side's model);
3. `PairRetargeter.solve` retargets each hand alone (limits, self-penetration);
4. per hand, the teleoperation safety (`TeleopSafety`: a lost hand holds, then eases to
   neutral, only that robot hand) and the wrist drive (`WristFollower`: speed limits,
   workspace box) give what would be sent;
5. `PairRetargeter.secure`: the pair guard, nothing within or between the two robot
   hands penetrates deeper than the tolerance (MuJoCo's collision detection), moved back
   toward the last pair command sent otherwise;
6. `PairSimulation.step` runs both robots, and the sinks take a `BimanualResult`.

Units: m, rad, s. Timings [s] per stage, latency from frame arrival to the pair command.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from handbridge.errors import ConfigError
from handbridge.hand.stage import HandIK
from handbridge.methods import MATCH_METHODS, MatchMethod, RetargetMethod
from handbridge.pipeline import (
    LoopRecord,
    StageSummary,
    StageTimes,
    step_frames,
)
from handbridge.retarget.teleop_safety import (
    SafetyConfig,
    SafetyMode,
    TeleopSafety,
    WristDrive,
    pose7,
)
from handbridge.stereo.frame import StereoFrame

if TYPE_CHECKING:
    from handbridge.hand.pose import HandPose
    from handbridge.retarget.command import RobotCommand
    from handbridge.retarget.pair import PairCommand
    from handbridge.sim.pair import PairState
    from handbridge.vision.observation import BimanualObservation

BIMANUAL_STAGES: tuple[str, ...] = ("track", "ik", "retarget", "safety", "sim", "sinks")
"""Timed stages (``safety`` holds the teleop safety, the wrists and the pair guard)."""


@dataclass(frozen=True)
class BimanualLoopConfig(LoopRecord):
    """Which stages the two-hand loop is built from."""

    RECORD_NAME: ClassVar[str] = "two-hand loop config"

    robot: str = "allegro"
    """The right hand's robot (and the left's unless `robot_left`)."""
    robot_left: str | None = None
    """The left hand's robot; None: the left model of `robot`."""
    method: MatchMethod = "dtw"
    """Stereo contour matching of the trackers."""
    retarget: RetargetMethod | None = None
    """Retargeting method of both hands; None: each config's default."""
    scene: str = "table"
    """Simulation scene (see `handbridge.sim.SCENES`)."""
    hand_length: float = 0.18
    """Both human hands' length, wrist to middle fingertip [m]."""
    simulate: bool = True
    """Build the pair simulation."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """Teleoperation safety of each hand (hold, ease, velocity limit)."""
    wrist: WristDrive = field(default_factory=WristDrive)
    """How each wrist drives its robot's floating base (map, limits)."""
    frame_time: float | None = None
    """Simulated time per frame [s]; None: 1/30 s."""
    threads: bool = False
    """Measure the second hand in a thread of its own while the first is measured
    (`BimanualTracker` ``threads``): the same outputs and process CPU time; the wall
    time gains only where a second core is free (on the loaded 2-core machine, 6-16
    processes wanting the cores, `benchmarks/bench_pipeline.py --hands 2` found no
    consistent gain either way)."""

    def __post_init__(self) -> None:
        if self.method not in MATCH_METHODS:
            raise ConfigError(f"method {self.method!r} unknown; valid: {MATCH_METHODS}")
        if not (math.isfinite(self.hand_length) and 0.1 <= self.hand_length <= 0.3):
            raise ConfigError(f"hand_length must be in [0.1, 0.3] m, got {self.hand_length!r}")

    @classmethod
    def _own_fields(cls, data: dict[str, Any]) -> dict[str, Any]:
        if "safety" in data and data["safety"] is None:
            raise ConfigError("two-hand loop config safety must be an object, got None")
        if "threads" in data and not isinstance(data["threads"], bool):
            raise ConfigError(
                f"two-hand loop config threads must be true or false, got {data['threads']!r}"
            )
        return data


@dataclass(frozen=True, eq=False)
class BimanualResult:
    """Everything the loop made of one frame.

    Attributes:
        frame: the input pair (with the renderer's ground truth, if any).
        observation: the tracker's `BimanualObservation`.
        poses: (left, right) `HandPose` or None (that hand not there).
        raw: (left, right) each retargeter's `RobotCommand` before the safety stages.
        command: the `PairCommand` sent.
        state: the `PairState`, None without a simulation.
        safety: (left, right) what each hand's teleop safety did.
        timings: stage -> seconds [s] (`BIMANUAL_STAGES` and ``wait``).
        latency: frame arrival to the pair command [s].
    """

    frame: StereoFrame
    observation: BimanualObservation
    poses: tuple[HandPose | None, HandPose | None]
    raw: tuple[RobotCommand, RobotCommand]
    command: PairCommand
    state: PairState | None
    safety: tuple[SafetyMode, SafetyMode]
    timings: dict[str, float]
    latency: float

    @property
    def index(self) -> int:
        """The frame index."""
        return int(self.frame.index)


class BimanualLoop:
    """The default two-hand stages (see the module docstring).

    Attributes:
        config, rig, tracker, ik, pair (the `PairRetargeter`), safeties (one
        `TeleopSafety` per hand), wrists (one `WristFollower` per hand, None without a
        simulation), simulation (the `PairSimulation` or None).
    """

    def __init__(self, config: BimanualLoopConfig, rig: Any = None) -> None:
        from handbridge.hand import HandModel
        from handbridge.retarget.pair import PairRetargeter, facing_wrists, pair_configs
        from handbridge.retarget.teleop_safety import WristFollower
        from handbridge.sim.base import matrix_from_pose7
        from handbridge.stereo import default_rig
        from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
        from handbridge.vision.tracker_config import TrackerConfig

        self.config = config
        self.rig = default_rig() if rig is None else rig
        tracker_cfg = TrackerConfig(method=config.method, hand_length=config.hand_length)
        self.tracker = BimanualTracker(
            self.rig, BimanualConfig(tracker=tracker_cfg), threads=config.threads
        )
        self.ik = HandIK(HandModel.default(side="right", hand_length=config.hand_length))
        configs = pair_configs(config.robot, config.robot_left)
        self.pair = PairRetargeter(configs, config.retarget, config.wrist.workspace)
        self.pair.reset(facing_wrists([0.3])[0])
        self.safeties = tuple(
            TeleopSafety(r.robot.limits, r.neutral, config.safety) for r in self.pair.retargeters
        )
        starts = np.stack([matrix_from_pose7(r) for r in self.pair.roots])
        self.wrists: tuple[Any, Any] | None = None
        self.simulation: Any = None
        if config.simulate:
            from handbridge.sim import SimConfig
            from handbridge.sim.pair import PairSimulation

            sim = SimConfig(base="floating")
            if config.frame_time is not None:
                sim = dataclasses.replace(sim, frame_time=config.frame_time)
            names = [c.name for c in configs]
            self.simulation = PairSimulation(self.pair.robots, starts, config.scene, sim, names)
        if config.wrist.follow:
            drive = config.wrist
            self.wrists = (
                WristFollower(self.pair.mappers[0], starts[0], drive.limits, drive.clutch),
                WristFollower(self.pair.mappers[1], starts[1], drive.limits, drive.clutch),
            )

    def reset(self) -> None:
        """Back to the start: both robots at neutral, side by side (the default start),
        tracker, safeties and wrists without history, the simulation at time 0."""
        from handbridge.retarget.pair import facing_wrists
        from handbridge.sim.base import matrix_from_pose7

        self.pair.reset(facing_wrists([0.3])[0])
        self.tracker.reset()
        self.ik.reset()
        starts = np.stack([matrix_from_pose7(r) for r in self.pair.roots])
        for h in range(2):
            self.safeties[h].reset()
            if self.wrists is not None:
                self.wrists[h].mapper.reset()
                self.wrists[h].safety.reset(starts[h])
        if self.simulation is not None:
            self.simulation.reset(starts)

    def pipeline(
        self, source: Iterable[StereoFrame], sinks: Sequence[Any] = ()
    ) -> BimanualPipeline:
        """A `BimanualPipeline` of these stages on ``source``."""
        return BimanualPipeline(self, source, sinks)

    def metadata(self) -> dict[str, Any]:
        """What a capture stores to rebuild this loop."""
        return {
            "hands": 2,
            "hand_sides": ["left", "right"],
            "robots": [c.name for c in self.pair.configs],
            "loop": self.config.to_record(),
            "rig": self.rig.to_record(),
        }

    def close(self) -> None:
        """Release the simulation's renderers and the tracker's thread."""
        self.tracker.close()
        if self.simulation is not None:
            self.simulation.close()


class PairClutch:
    """Both wrists' clutch as one (the viewer's clutch key): engaging it holds both robot
    hands while the human hands move; on release both workspaces re-centre.

    Args:
        wrists: the loop's (left, right) `WristFollower` s.
    """

    def __init__(self, wrists: Sequence[Any]) -> None:
        self.wrists = tuple(wrists)

    @property
    def clutched(self) -> bool:
        """Whether the clutch is engaged (the left wrist's, the same as the right's)."""
        return bool(self.wrists[0].clutched)

    def clutch(self, engaged: bool) -> None:
        """Engage or release both wrists' clutch."""
        for wrist in self.wrists:
            wrist.clutch(engaged)


class BimanualPipeline:
    """Runs a `BimanualLoop` frame by frame on a source (see the module docstring)."""

    def __init__(
        self, loop: BimanualLoop, source: Iterable[StereoFrame], sinks: Sequence[Any] = ()
    ) -> None:
        self.loop = loop
        self.source = source
        self.sinks = tuple(sinks)
        self.times = StageTimes()
        self.frames = 0
        self.hand_frames = [0, 0]
        self.stop_reason: str | None = None
        """Why `run` ended before the source did (a sink's ``stop_reason``: a viewer
        window closed), or None."""

    def step(self, frame: StereoFrame, arrival: float, wait: float = 0.0) -> BimanualResult:
        """Every stage on one frame that arrived at ``arrival`` (perf_counter) [s]."""
        loop, clock, t = self.loop, time.perf_counter, float(frame.timestamp)
        t0 = clock()
        obs = loop.tracker.observe(frame.without_truth())
        t1 = clock()
        poses = tuple(loop.ik.solve(o) for o in obs.hands)
        keypoints = [
            None if p is None else np.asarray(loop.ik.model(p.side).forward_hand(p.angles))
            for p in poses
        ]
        t2 = clock()
        raw = loop.pair.solve(keypoints, t, int(frame.index))
        t3 = clock()
        q, modes, roots = [], [], loop.pair.roots
        for h in range(2):
            valid = raw[h] if poses[h] is not None and not raw[h].held else None
            out = loop.safeties[h].step(None if valid is None else valid.q, t)
            q.append(out.q)
            modes.append(out.mode)
            if loop.wrists is not None:
                wrist = None if poses[h] is None else poses[h].wrist_pose
                roots[h] = pose7(loop.wrists[h].step(wrist, t).pose)
        command = loop.pair.secure(raw, q, roots, t3, [m != "tracking" for m in modes])
        t4 = clock()
        state = loop.simulation.step(command) if loop.simulation is not None else None
        t5 = clock()
        timings = {"wait": wait, "track": t1 - t0, "ik": t2 - t1, "retarget": t3 - t2}
        timings["safety"] = t4 - t3
        if state is not None:
            timings["sim"] = t5 - t4
        result = BimanualResult(
            frame,
            obs,
            (poses[0], poses[1]),
            (raw[0], raw[1]),
            command,
            state,
            (modes[0], modes[1]),
            timings,
            t4 - arrival,
        )
        for sink in self.sinks:
            sink.consume(result)
        timings["sinks"] = clock() - t5
        for stage, seconds in timings.items():
            self.times.add(stage, seconds)
        self.times.add("latency", result.latency)
        self.frames += 1
        for h in range(2):
            self.hand_frames[h] += poses[h] is not None
        return result

    def run(self, max_frames: int | None = None) -> Iterator[BimanualResult]:
        """Run until the source ends (or ``max_frames``); sinks closed at the end."""

        def more() -> bool:
            return max_frames is None or self.frames < max_frames

        try:
            self.stop_reason = yield from step_frames(self.source, self.step, self.sinks, more)
        finally:
            for sink in self.sinks:
                sink.close()
            close = getattr(self.source, "close", None)
            if callable(close):
                close()

    def summary(self) -> dict[str, StageSummary]:
        """Stage -> median, p95, mean [s] (and ``latency``)."""
        names = ("wait", *BIMANUAL_STAGES, "latency")
        return {s: self.times.summary(s) for s in names if s in self.times.stages()}


__all__ = [
    "BIMANUAL_STAGES",
    "BimanualLoop",
    "BimanualLoopConfig",
    "BimanualPipeline",
    "BimanualResult",
    "PairClutch",
]
