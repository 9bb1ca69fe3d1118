"""Pipeline wiring with stand-in stages: timing, safety on loss, capture, replay, memory.

The stand-in tracker reads its "measurement" from the image bytes (float64 tips and palm
pose packed into pixels), so a capture with lossless images replays bit-exactly through
the real recorder, source and IK, and every assertion here can fail.
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from handbridge.errors import ConfigError, SourceError
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.hand.stage import HandIK
from handbridge.io.capture import CaptureConfig, CaptureReader, CaptureWriter
from handbridge.io.sinks import CaptureSink
from handbridge.io.sources import RecordingSource
from handbridge.pipeline import (
    FrameResult,
    Pipeline,
    StageMissingError,
    StageTimes,
)
from handbridge.retarget.command import RobotCommand
from handbridge.retarget.teleop_safety import SafetyConfig
from handbridge.serial import array_to_record
from handbridge.stereo.frame import StereoFrame

N_JOINTS = 4
JOINTS = tuple(f"j{i}" for i in range(N_JOINTS))
SHAPE = (8, 11, 3)  # 264 bytes >= 33 float64


@dataclass(frozen=True)
class FakeObservation:
    index: int
    timestamp: float
    has_hand: bool
    side: str
    tips: np.ndarray
    palm_pose: np.ndarray
    tips_seen: np.ndarray = field(default_factory=lambda: np.ones(5, bool))

    def to_record(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "has_hand": self.has_hand,
            "tips": array_to_record(self.tips),
            "palm_pose": array_to_record(self.palm_pose),
        }


def _pack(tips: np.ndarray | None, palm: np.ndarray | None) -> np.ndarray:
    values = np.zeros(33)
    if tips is not None and palm is not None:
        values[0] = 1.0
        values[1:16] = tips.ravel()
        values[16:32] = palm.ravel()
    raw = np.zeros(int(np.prod(SHAPE)), np.uint8)
    raw[: values.nbytes] = np.frombuffer(values.tobytes(), np.uint8)
    return raw.reshape(SHAPE)


class BytesTracker:
    def __init__(self) -> None:
        self.calls = 0

    def observe(self, frame: StereoFrame) -> FakeObservation:
        assert frame.truth is None, "the tracker must never see ground truth"
        self.calls += 1
        values = np.frombuffer(np.ascontiguousarray(frame.left).tobytes()[: 33 * 8], np.float64)
        has = bool(values[0] == 1.0)
        return FakeObservation(
            frame.index,
            frame.timestamp,
            has,
            "right",
            values[1:16].reshape(5, 3).copy(),
            values[16:32].reshape(4, 4).copy(),
        )


class TipRetargeter:
    """q_i = a smooth function of the index fingertip, deliberately beyond the limits."""

    def __init__(self) -> None:
        self.last = np.array([0.0, 0.0, 0.5, 0.0])

    def retarget(self, keypoints: np.ndarray | None, t: float, index: int) -> RobotCommand:
        if keypoints is None:
            return RobotCommand(
                "fake", JOINTS, self.last, np.zeros(4), np.inf, False, True, index=index
            )
        tip = keypoints[8]
        self.last = np.array([tip[0] * 20, tip[1] * 20, tip[2] * 10 - 1.0, np.sum(tip) * 5])
        return RobotCommand("fake", JOINTS, self.last, np.zeros(4), np.inf, True, index=index)


class FakeRobot:
    limits = np.array([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.5], [-0.5, 0.5]])
    joint_names = JOINTS

    def neutral(self) -> np.ndarray:
        return np.array([0.0, 0.0, 0.5, 0.0])

    def joint_indices(self, names: tuple[str, ...]) -> np.ndarray:
        return np.array([JOINTS.index(n) for n in names])


class CountingSim:
    def __init__(self) -> None:
        self.targets: list[dict[str, float] | None] = []

    def step(self, command: Any) -> None:
        self.targets.append(command)


def _world(n: int, gap: range, seed: int = 3) -> list[tuple[StereoFrame, HandPose]]:
    """Frames whose images pack the true tips and palm; no hand during `gap`."""
    rng = np.random.default_rng(seed)
    model = HandModel.default()
    out = []
    a = model.random_angles(rng, 1)[0]
    b = model.random_angles(rng, 1)[0]
    for i in range(n):
        s = 0.5 - 0.5 * np.cos(np.pi * i / max(n - 1, 1))
        wrist = np.eye(4)
        wrist[:3, 3] = (0.02 * np.sin(i / 5), 0.01 * i / n, 0.5)
        pose = HandPose("right", wrist, (1 - s) * a + s * b)
        tips = model.forward(pose)[list(TIP_INDICES)]
        image = _pack(None, None) if i in gap else _pack(tips, wrist)
        out.append((StereoFrame(image, image, i / 30, i / 30, i, truth=pose), pose))
    return out


def _pipeline(frames: Any, sinks: tuple = (), sim: Any = None, **kw: Any) -> Pipeline:
    return Pipeline(
        frames,
        BytesTracker(),
        HandIK(HandModel.default()),
        TipRetargeter(),
        sim,
        sinks,
        robot=FakeRobot(),
        **kw,
    )


def test_stages_run_in_order_and_are_timed() -> None:
    world = _world(40, gap=range(15, 30))
    sim = CountingSim()
    results = list(_pipeline([f for f, _ in world], sim=sim).run())
    assert [r.index for r in results] == list(range(40))
    model = HandModel.default()
    for r, (_, truth) in zip(results, world, strict=True):
        assert set(r.timings) == {"wait", "track", "ik", "retarget", "safety", "sim", "sinks"}
        assert r.timings["sim"] >= 0
        assert all(v >= 0 for v in r.timings.values()) and r.latency > 0
        if r.pose is not None:
            # exact tips and palm: the IK recovers the fingertips (closed form)
            assert np.allclose(
                model.forward(r.pose)[list(TIP_INDICES)],
                model.forward(truth)[list(TIP_INDICES)],
                atol=1e-6,
            )
    assert all(r.pose is None for r in results[15:30])
    assert len(sim.targets) == 40


def test_safety_holds_eases_and_rate_limits_on_loss() -> None:
    world = _world(120, gap=range(40, 110))
    cfg = SafetyConfig(max_velocity=2.0, hold_time=0.3, ease_time=0.5)
    results = list(_pipeline([f for f, _ in world], safety=cfg).run())
    lim = FakeRobot.limits
    q = np.array([r.command.q for r in results if r.command is not None])
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1]), "never outside the limits"
    assert np.max(np.abs(np.diff(q, axis=0))) <= 2.0 / 30 + 1e-9, "velocity limit"
    modes = [r.safety for r in results]
    assert modes[40:49] == ["holding"] * 9
    assert "easing" in modes[40:110] and modes[109] == "neutral"
    assert np.allclose(results[109].command.q, FakeRobot().neutral())
    assert results[45].command.held and results[45].raw_command.held
    assert modes[110] == "tracking" and not results[110].command.held
    report_pipe = _pipeline([f for f, _ in world], safety=cfg)
    report = report_pipe.run_all()
    assert report.frames == 120 and report.hand_frames == 50
    assert {s.stage for s in report.stages} >= {"track", "ik", "retarget", "safety"}
    assert report.latency.p95 >= report.latency.median > 0


def test_capture_then_replay_reproduces_commands_exactly(tmp_path: Path) -> None:
    world = _world(60, gap=range(20, 35))
    path = tmp_path / "cap.mcap"
    writer = CaptureWriter(path, {"robot": "fake"}, CaptureConfig(image_format="png"))
    recorded = [r.command for r in _pipeline([f for f, _ in world], (CaptureSink(writer),)).run()]
    reader = CaptureReader(path)
    stored = list(reader.commands())
    assert len(stored) == len([c for c in recorded if c is not None]) == 60
    for a, b in zip(stored, recorded, strict=True):
        assert a.q.tobytes() == b.q.tobytes() and a.held == b.held and a.index == b.index
    # Replay: the recorded images through the same stages give the same commands, bit for bit.
    replayed = [r.command for r in _pipeline(RecordingSource(path)).run()]
    assert len(replayed) == 60
    for a, b in zip(stored, replayed, strict=True):
        assert a.q.tobytes() == b.q.tobytes(), (a.index, a.q, b.q)
    assert reader.summary.counts["/pipeline/frame"] == 60


class _Breaks:
    """A source that fails after n frames (a camera error mid-run)."""

    def __init__(self, frames: list[StereoFrame], n: int) -> None:
        self.frames, self.n, self.closed = frames, n, False

    def __iter__(self) -> Iterator[StereoFrame]:
        for i, f in enumerate(self.frames):
            if i == self.n:
                raise SourceError("camera 1 exploded")
            yield f

    def close(self) -> None:
        self.closed = True


def test_a_failing_source_loses_nothing_already_captured(tmp_path: Path) -> None:
    world = _world(30, gap=range(0))
    path = tmp_path / "cap.mcap"
    source = _Breaks([f for f, _ in world], 17)
    pipe = _pipeline(source, (CaptureSink(CaptureWriter(path)),))
    with pytest.raises(SourceError, match="exploded"):
        for _ in pipe.run():
            pass
    assert source.closed
    reader = CaptureReader(path)
    assert reader.truncated is None, "the sink was closed properly"
    assert [c.index for c in reader.commands()] == list(range(17))


def test_stopping_early_closes_sinks(tmp_path: Path) -> None:
    world = _world(30, gap=range(0))
    path = tmp_path / "cap.mcap"
    pipe = _pipeline([f for f, _ in world], (CaptureSink(CaptureWriter(path)),))
    assert len(list(pipe.run(max_frames=5))) == 5
    assert CaptureReader(path).summary.counts["/robot/command"] == 5


class _ConstIK:
    """A cheap IK stand-in (the memory test is about the pipeline, not the IK)."""

    def __init__(self) -> None:
        self._model = HandModel.default()
        self._pose = self._model.neutral_pose()

    def model(self, side: str) -> HandModel:
        return self._model

    def solve(self, observation: Any) -> HandPose:
        return self._pose


def test_memory_is_flat_over_many_frames() -> None:
    base = _world(1, gap=range(0))[0][0]

    def frames(n: int) -> Iterator[StereoFrame]:
        for i in range(n):
            yield StereoFrame(base.left, base.right, i / 30, i / 30, i)

    def peak(n: int) -> int:
        pipe = Pipeline(
            frames(n), BytesTracker(), _ConstIK(), TipRetargeter(), robot=FakeRobot(), capacity=64
        )
        tracemalloc.start()
        for _ in pipe.run():
            pass
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    small, large = peak(100), peak(1500)
    assert large < small + 32 * 1024, (small, large)


def test_stage_times_ring_buffer_and_missing_stages() -> None:
    times = StageTimes(capacity=4)
    for v in range(10):
        times.add("x", float(v))
    assert sorted(times.values("x")) == [6.0, 7.0, 8.0, 9.0]
    assert times.summary("x").frames == 10
    with pytest.raises(StageMissingError, match="tracker stage object has no observe"):
        Pipeline([], object(), HandIK(HandModel.default()), TipRetargeter())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="needs the robot"):
        Pipeline([], BytesTracker(), HandIK(HandModel.default()), TipRetargeter())
    assert isinstance(FrameResult, type)
