"""Replay a capture: re-run the recorded loop and compare with what it recorded.

A capture with lossless images (zstd, png) is re-tracked: the loop its metadata describes
(robot, method, safety, rig) runs on its images and every robot command must equal the
recorded one bit for bit (`RobotCommand.replays`). A capture without images (or with
``commands_only``) replays its commands into the simulation and compares the simulated
joint positions with the recorded ones.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import HandbridgeError, RecordingError
from handbridge.pipeline import Loop, LoopConfig, build_loop

Progress = Callable[[Iterable[Any], int], Iterator[Any]]
"""Wraps the replayed frames (and their expected count) in a progress display."""


@dataclass(frozen=True)
class ReplayResult:
    """How much of a capture a replay reproduced."""

    capture: str
    """The capture file."""
    compared: int
    """Commands (or simulated states) compared."""
    matched: int
    """Of those, reproduced bit-exactly."""
    exact: bool
    """Something was compared and all of it matched."""
    what: str
    """What was compared, in words."""
    image_format: str | None
    """The capture's image encoding when its images were re-tracked, else None."""
    max_abs_difference: float
    """Largest |recorded - replayed| joint value [rad] (or qpos entry) of a mismatch."""
    first_mismatch_index: int | None
    """Frame index of the first mismatch, None when all matched."""
    truncated: str | None
    """Why the capture ends early (a killed recording), or None."""

    def as_dict(self) -> dict[str, Any]:
        """The result as JSON-ready values, in field order."""
        return dataclasses.asdict(self)


def loop_from_capture(reader: Any, simulate: bool) -> Loop:
    """The loop a capture was recorded with (its ``loop`` and ``rig`` metadata).

    Raises:
        RecordingError: the capture does not say how it was made.
    """
    from handbridge.stereo import StereoRig

    meta = reader.metadata
    try:
        loop_record = json.loads(meta["loop"])
        rig = StereoRig.from_record(json.loads(meta["rig"]))
        config = dataclasses.replace(LoopConfig.from_record(loop_record), simulate=simulate)
    except (KeyError, ValueError, TypeError, AttributeError, HandbridgeError) as exc:
        raise RecordingError(
            f"capture {str(reader.path)!r} does not say how it was made (loop/rig metadata: "
            f"{exc}); record it with `handbridge record`"
        ) from None
    return build_loop(config, rig)


def _no_progress(items: Iterable[Any], total: int) -> Iterator[Any]:
    yield from items


def replay_capture(
    capture: Path,
    *,
    video: Path | None = None,
    commands_only: bool = False,
    progress: Progress = _no_progress,
) -> ReplayResult:
    """Replay ``capture`` (see the module docstring).

    Args:
        capture: the capture file (.mcap).
        video: also write the replay's video here (the loop then simulates).
        commands_only: replay the commands into the simulation even when the capture
            holds images.
        progress: wraps the re-tracked frames for a progress display.

    Raises:
        RecordingError: the capture is unreadable, or has neither images nor states.
    """
    from handbridge.io.capture import TOPIC_COMMAND, TOPIC_STATE, CaptureReader

    reader = CaptureReader(capture)
    summary = reader.summary
    recorded = iter(reader.decoded(TOPIC_COMMAND))
    lossless = summary.image_pairs > 0 and not commands_only
    fmt = None
    if lossless:
        first = next(iter(reader.messages(["/camera/left/image"])), None)
        fmt = None if first is None else first.record["format"]
    has_states = summary.counts.get(TOPIC_STATE, 0) > 0
    loop = loop_from_capture(reader, simulate=bool(video) or (not lossless and has_states))
    try:
        if lossless:
            compared, matched, max_dq, first_bad = _retrack(
                loop, capture, recorded, video, summary.image_pairs, progress
            )
            what = "commands re-computed from the recorded images"
        else:
            states = iter(reader.decoded(TOPIC_STATE))
            compared, matched, max_dq, first_bad = _resimulate(loop, capture, recorded, states)
            what = "simulated states from the recorded commands"
    finally:
        loop.close()
    return ReplayResult(
        capture=str(capture),
        compared=compared,
        matched=matched,
        exact=compared > 0 and matched == compared,
        what=what,
        image_format=fmt,
        max_abs_difference=max_dq,
        first_mismatch_index=first_bad,
        truncated=summary.truncated,
    )


def _retrack(
    loop: Loop,
    capture: Path,
    recorded: Iterator[Any],
    video: Path | None,
    pairs: int,
    progress: Progress,
) -> tuple[int, int, float, int | None]:
    """Re-run the loop on the recorded images; compare each command with the recorded."""
    from handbridge.io.sources import RecordingSource
    from handbridge.io.video import DemoComposer, VideoSink

    compared = matched = 0
    max_dq = 0.0
    first_bad: int | None = None
    sinks: list[Any] = []
    if video:
        render = loop.simulation.render if loop.simulation is not None else None
        sinks.append(VideoSink(video, DemoComposer(loop.rig, loop.ik, (480, 360), render)))
    pipe = loop.pipeline(RecordingSource(capture), sinks)
    for result in progress(pipe.run(), pairs):
        if result.command is None:
            continue
        item = next(recorded, None)
        if item is None:
            break
        _, want = item
        compared += 1
        if want.replays(result.command):
            matched += 1
        else:
            first_bad = want.index if first_bad is None else first_bad
            if want.q.shape == result.command.q.shape:
                max_dq = max(max_dq, float(np.max(np.abs(want.q - result.command.q))))
    return compared, matched, max_dq, first_bad


def _resimulate(
    loop: Loop, capture: Path, recorded: Iterator[Any], states: Iterator[Any]
) -> tuple[int, int, float, int | None]:
    """Step the simulation with the recorded commands; compare each state's qpos."""
    from handbridge.sim.base import matrix_from_pose7

    simulation = loop.simulation
    if simulation is None:
        raise RecordingError(
            f"capture {str(capture)!r} has neither images nor simulator states; nothing to replay"
        )
    compared = matched = 0
    max_dq = 0.0
    first_bad: int | None = None
    for _, command in recorded:
        if command.base_pose.size and simulation.floating:
            simulation.set_base_target(matrix_from_pose7(command.base_pose))
        state = simulation.step(command.as_dict())
        item = next(states, None)
        if item is None:
            break
        compared += 1
        want_state = item[1]
        if want_state.qpos.tobytes() == state.qpos.tobytes():
            matched += 1
        else:
            first_bad = command.index if first_bad is None else first_bad
            max_dq = max(max_dq, float(np.max(np.abs(want_state.qpos - state.qpos))))
    return compared, matched, max_dq, first_bad
