"""Captures of the two-hand loop: per-hand topics, and a replay that checks every bit.

A two-hand capture is an ordinary capture file (`handbridge.io.capture`: MCAP, both
camera images losslessly by default) whose metadata say ``hands`` = 2, with the values of
each hand on topics of its side (hand 0 the user's left hand)::

    /hand/left/observation  /hand/right/observation   HandObservation
    /hand/left/pose         /hand/right/pose          HandPose (frames with that hand)
    /robot/left/command     /robot/right/command      RobotCommand sent (base_pose: root)
    /sim/left/state         /sim/right/state          SimState (with a simulation)
    /pipeline/pair                                    per frame: has_hand (2), safety (2),
                                                      between [m], within (2) [m],
                                                      pair_backoff (2), latency [s], timings

`PairCaptureSink` writes them from `BimanualResult`s; `pair_loop_from_capture` rebuilds
the loop from the metadata; `replay_pair` runs it again on the recorded images and
compares every command with the recorded one bit for bit (`RobotCommand.replays`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from handbridge.errors import HandbridgeError, RecordingError

SIDES: tuple[str, str] = ("left", "right")
TOPIC_PAIR = "/pipeline/pair"


def topic(kind: str, side: str) -> str:
    """The topic of a value ``kind`` (observation, pose, command, state) of one side."""
    prefix = {"observation": "/hand", "pose": "/hand", "command": "/robot", "state": "/sim"}
    return f"{prefix[kind]}/{side}/{kind}"


def is_pair_capture(reader: Any) -> bool:
    """Whether a `CaptureReader`'s file was recorded by the two-hand loop."""
    return str(reader.metadata.get("hands", "1")) == "2"


class PairCaptureSink:
    """Writes every `BimanualResult` into a capture (`CaptureWriter`); closing it closes
    the writer."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer

    def consume(self, result: Any) -> None:
        w, t, i = self.writer, float(result.frame.timestamp), result.index
        w.write_frame(result.frame)
        for h, side in enumerate(SIDES):
            w.write_value(topic("observation", side), result.observation.hands[h], t, i)
            if result.poses[h] is not None:
                w.write_value(topic("pose", side), result.poses[h], t, i)
            w.write_value(topic("command", side), result.command.commands[h], t, i)
            if result.state is not None:
                w.write_value(topic("state", side), result.state.states[h], t, i)
        c = result.command
        w.write_record(
            TOPIC_PAIR,
            {
                "index": i,
                "t": t,
                "has_hand": [p is not None for p in result.poses],
                "safety": list(result.safety),
                "between": float(c.between),
                "within": [float(v) for v in c.within],
                "pair_backoff": [bool(v) for v in c.pair_backoff],
                "latency": float(result.latency),
                "timings": dict(result.timings),
            },
            t,
            i,
        )

    def close(self) -> None:
        self.writer.close()


def open_pair_capture(path: str | Path, loop: Any, overwrite: bool = False, **kw: Any) -> Any:
    """A `CaptureWriter` for the two-hand ``loop`` (its metadata say how to rebuild it);
    ``kw`` are `CaptureConfig` fields."""
    from handbridge.io.capture import CaptureConfig, CaptureWriter

    return CaptureWriter(path, loop.metadata(), CaptureConfig(**kw), overwrite=overwrite)


def pair_loop_from_capture(reader: Any, simulate: bool = False) -> Any:
    """The `BimanualLoop` a two-hand capture was recorded with.

    Raises:
        RecordingError: not a two-hand capture, or metadata that do not rebuild a loop.
    """
    from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
    from handbridge.stereo import StereoRig

    if not is_pair_capture(reader):
        raise RecordingError(f"capture {str(reader.path)!r} holds one hand, not two")
    meta = reader.metadata
    try:
        config = BimanualLoopConfig.from_record(json.loads(meta["loop"]))
        rig = StereoRig.from_record(json.loads(meta["rig"]))
    except (KeyError, ValueError, TypeError, HandbridgeError) as exc:
        raise RecordingError(
            f"capture {str(reader.path)!r} does not say how it was made (loop/rig metadata: "
            f"{exc}); record it with `handbridge record --hands 2`"
        ) from None
    return BimanualLoop(dataclasses.replace(config, simulate=simulate), rig)


def pair_commands(reader: Any) -> Iterator[tuple[Any, Any]]:
    """The recorded (left, right) `RobotCommand`s, frame by frame."""
    from handbridge.retarget.command import RobotCommand

    by_side = []
    for side in SIDES:
        values = {}
        for message in reader.messages([topic("command", side)]):
            values[message.sequence] = RobotCommand.from_record(message.record)
        by_side.append(values)
    for index in sorted(set(by_side[0]) & set(by_side[1])):
        yield by_side[0][index], by_side[1][index]


class PairReplay(NamedTuple):
    """What `replay_pair` found.

    Attributes:
        compared: frames compared (both hands each).
        matched: frames whose two commands were reproduced bit for bit.
        first_mismatch: frame index of the first difference, or None.
        max_abs_difference: largest joint target difference [rad] (`resimulate_pair`:
            largest qpos entry difference) of a mismatch (0 when exact).
    """

    compared: int
    matched: int
    first_mismatch: int | None
    max_abs_difference: float

    @property
    def exact(self) -> bool:
        """Every compared frame reproduced, and at least one compared."""
        return self.compared > 0 and self.matched == self.compared


class _Tally:
    """Frames compared and matched by a replay, its first and largest difference."""

    def __init__(self) -> None:
        self.compared = self.matched = 0
        self.first: int | None = None
        self.worst = 0.0

    def add(self, index: int, same: bool, values: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """One frame: ``same`` whether both hands reproduced; ``values`` (recorded,
        replayed) arrays of each hand for the largest difference of a mismatch."""
        self.compared += 1
        if same:
            self.matched += 1
            return
        self.first = index if self.first is None else self.first
        for want, got in values:
            if want.shape == got.shape:
                self.worst = max(self.worst, float(np.max(np.abs(want - got))))

    def result(self) -> PairReplay:
        """The counts as a `PairReplay`."""
        return PairReplay(self.compared, self.matched, self.first, self.worst)


def replay_pair(
    path: str | Path, sinks: tuple[Any, ...] = (), simulate: bool = False, loop: Any = None
) -> PairReplay:
    """Run the two-hand loop again on a capture's images and compare its commands with
    the recorded ones, bit for bit.

    Args:
        path: the capture.
        sinks: also fed every result (a video), closed at the end.
        simulate: build the pair simulation (a video shows it).
        loop: the loop to run (`pair_loop_from_capture`; None: built here); closed here.

    Raises:
        RecordingError: not a two-hand capture, or one without images.
    """
    from handbridge.io.capture import CaptureReader
    from handbridge.io.sources import RecordingSource

    reader = CaptureReader(path)
    recorded = dict((c[1].index, c) for c in pair_commands(reader))
    loop = pair_loop_from_capture(reader, simulate) if loop is None else loop
    tally = _Tally()
    try:
        for result in loop.pipeline(RecordingSource(path), sinks).run():
            want = recorded.get(result.index)
            if want is None:
                continue
            got = result.command.commands
            same = all(w.replays(g) for w, g in zip(want, got, strict=True))
            tally.add(result.index, same, [(w.q, g.q) for w, g in zip(want, got, strict=True)])
    finally:
        loop.close()
    return tally.result()


def pair_states(reader: Any) -> tuple[dict[int, Any], dict[int, Any]]:
    """The recorded (left, right) `SimState` s, each by frame index."""
    from handbridge.sim.state import SimState

    return (
        {
            m.sequence: SimState.from_record(m.record)
            for m in reader.messages([topic("state", "left")])
        },
        {
            m.sequence: SimState.from_record(m.record)
            for m in reader.messages([topic("state", "right")])
        },
    )


def resimulate_pair(path: str | Path) -> PairReplay:
    """Step the pair simulation with a capture's recorded commands (no re-tracking) and
    compare each frame's simulated joint positions of both hands with the recorded
    states, bit for bit (the two-hand ``replay --commands-only``).

    Raises:
        RecordingError: not a two-hand capture, or one without simulator states.
    """
    from handbridge.io.capture import CaptureReader

    reader = CaptureReader(path)
    states = pair_states(reader)
    if not (states[0] and states[1]):
        raise RecordingError(
            f"capture {str(path)!r} has no simulator states of both hands (recorded without "
            "the simulation); replay it from its images (leave out --commands-only)"
        )
    loop = pair_loop_from_capture(reader, simulate=True)
    tally = _Tally()
    try:
        for commands in pair_commands(reader):
            got = loop.simulation.step(commands).states
            index = commands[1].index
            if index not in states[0] or index not in states[1]:
                continue
            qpos = [(states[h][index].qpos, got[h].qpos) for h in range(2)]
            tally.add(index, all(w.tobytes() == g.tobytes() for w, g in qpos), qpos)
    finally:
        loop.close()
    return tally.result()


__all__ = [
    "TOPIC_PAIR",
    "PairCaptureSink",
    "PairReplay",
    "is_pair_capture",
    "open_pair_capture",
    "pair_commands",
    "pair_loop_from_capture",
    "pair_states",
    "replay_pair",
    "resimulate_pair",
    "topic",
]
