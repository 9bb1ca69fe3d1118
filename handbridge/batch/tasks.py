"""One batch item: the work of one operation on one input, written atomically.

Every task reads one item, computes, and writes one output (a file or a folder) under a
temporary name that is renamed into place only when complete, so a killed run leaves no
half output and a rerun can trust any output it finds. Tasks are independent and
deterministic: the same item gives the same output bytes in any process.

Ops (item -> output ``OUT/<stem><suffix>``):

- ``track``: a capture with camera images -> ``.poses.npz``, the arrays of
  ``handbridge track`` (without its wall-time column);
- ``retarget``: a ``poses.npz`` (``joint_angles``) or keypoints ``.npy`` (N, 21, 3) ->
  ``.q.npz``, joint targets as ``handbridge retarget`` writes them (without wall times);
- ``export``: a capture -> ``.lerobot/``, a one-episode LeRobot v3.0 dataset;
- ``replay``: a capture -> ``.replay.json``, the commands re-computed from its images
  against the recorded ones (the item fails unless they match bit for bit).
"""

from __future__ import annotations

import io
import json
import os
import resource
import shutil
import time
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from handbridge.errors import ConfigError, HandbridgeError, RecordingError, check_at_least

if TYPE_CHECKING:
    from handbridge.hand.joints import Side
    from handbridge.pipeline import Loop

Op = Literal["track", "retarget", "export", "replay"]
OPS: tuple[str, ...] = ("track", "retarget", "export", "replay")
SUFFIXES: dict[str, str] = {
    "track": ".poses.npz",
    "retarget": ".q.npz",
    "export": ".lerobot",
    "replay": ".replay.json",
}
"""What each op appends to the item's stem to name its output."""


@dataclass(frozen=True)
class TaskOptions:
    """Settings shared by every item of a batch."""

    robot: str = "allegro"
    """retarget: robot of a shipped config (``allegro``, ``shadow``, ``leap``, ...)."""
    side: str = "right"
    """retarget: hand side, ``"right"`` or ``"left"``."""


@dataclass(frozen=True)
class ItemResult:
    """What one item did."""

    item: str
    output: str
    status: Literal["done", "skipped", "failed"]
    frames: int = 0
    seconds: float = 0.0
    """Wall time of the task in its worker [s]."""
    cpu_seconds: float = 0.0
    """CPU time of the task in its worker (all its threads) [s]."""
    error: str = ""
    """The failure, as the user would read it (no traceback)."""
    worker: int = 0
    """Process id of the worker that ran it."""
    peak_rss_mb: float = 0.0
    """Peak resident memory of that worker after the task [MiB]."""

    def to_record(self) -> dict[str, Any]:
        """JSON-able dict."""
        return asdict(self)


def output_path(op: str, item: str | Path, out_dir: str | Path) -> Path:
    """Where ``op`` writes the output of ``item``."""
    if op not in SUFFIXES:
        raise ConfigError(f"batch op {op!r} unknown; valid: {', '.join(OPS)}")
    name = Path(item).name
    for suffix in (".mcap", ".npz", ".npy"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    if name.endswith(".poses"):
        name = name[: -len(".poses")]
    return Path(out_dir) / (name + SUFFIXES[op])


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """An ``.npz`` with fixed entry dates, so equal arrays give equal bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for key, value in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, buffer.getvalue())


def _temporary(final: Path) -> Path:
    return final.with_name(f".{final.name}.part-{os.getpid()}")


def _publish(tmp: Path, final: Path) -> None:
    if final.exists():  # another run finished it meanwhile: keep the first
        if tmp.is_dir():
            shutil.rmtree(tmp)
        else:
            tmp.unlink()
        return
    tmp.rename(final)


# --------------------------------------------------------------------------- ops


LOOP_CACHE_SIZE = 4
"""Loops (distinct capture set-ups: robot, method, rig) a worker keeps built."""


class LoopCache:
    """The loops one worker has built, by the capture metadata they were built from.

    A capture's loop is rebuilt for every item from its own metadata; in a batch most
    items share one set-up, so a worker loads and compiles the immutable parts (robot
    config, robot model, hand model, rig) once and gives each item `Loop.fresh`: the
    same parts, new stages, outputs byte for byte those of a new `build_loop`. It holds
    at most `LOOP_CACHE_SIZE` set-ups (the least recently used goes), so memory stays
    bounded over any number of items.
    """

    def __init__(self, size: int = LOOP_CACHE_SIZE) -> None:
        check_at_least(size, 1, "loop cache size")
        self._size = size
        self._loops: OrderedDict[tuple[str, str], Loop] = OrderedDict()

    def __len__(self) -> int:
        return len(self._loops)

    def loop_for(self, reader: Any) -> Loop:
        """A loop with fresh stages for the capture ``reader`` reads (`_loop_from_capture`)."""
        key = (reader.metadata.get("loop", ""), reader.metadata.get("rig", ""))
        kept = self._loops.get(key)
        if kept is not None:
            self._loops.move_to_end(key)
            return kept.fresh()
        loop = _loop_from_capture(reader)
        self._loops[key] = loop  # its stages are replaced by each `fresh`, never reused
        if len(self._loops) > self._size:
            self._loops.popitem(last=False)
        return loop


def _loop_from_capture(reader: Any) -> Loop:
    import dataclasses

    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.stereo import StereoRig

    try:
        loop_record = json.loads(reader.metadata["loop"])
        rig = StereoRig.from_record(json.loads(reader.metadata["rig"]))
    except (KeyError, ValueError) as exc:
        raise RecordingError(
            f"capture {str(reader.path)!r} does not say how it was made (loop/rig metadata: "
            f"{exc}); record it with `handbridge record`"
        ) from None
    config = dataclasses.replace(LoopConfig.from_record(loop_record), simulate=False)
    return build_loop(config, rig)


def _loop(reader: Any, loops: LoopCache | None) -> Loop:
    return _loop_from_capture(reader) if loops is None else loops.loop_for(reader)


def _track(item: Path, tmp: Path, loops: LoopCache | None) -> int:
    from handbridge.hand.stage import solve_pose
    from handbridge.io.capture import CaptureReader
    from handbridge.io.pose_arrays import observations_to_arrays
    from handbridge.io.sources import RecordingSource

    reader = CaptureReader(item)
    loop = _loop(reader, loops)
    observations, poses = [], []
    prev = None
    try:
        with RecordingSource(item) as source:
            for frame in source:
                obs = loop.tracker.observe(frame.without_truth())
                pose = solve_pose(loop.hand_model, obs, prev)
                prev = pose or prev
                observations.append(obs)
                poses.append(pose)
    finally:
        loop.close()
    arrays = observations_to_arrays(observations, poses, loop.hand_model)
    arrays.pop("time_perception")  # wall time differs run to run; the output must not
    write_npz(tmp, arrays)
    return len(observations)


def _retarget(item: Path, tmp: Path, options: TaskOptions) -> int:
    from handbridge.hand import HandModel
    from handbridge.retarget import build_retargeter, config_for
    from handbridge.retarget.summary import stack_commands

    try:
        data = np.load(item, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{str(item)!r} is not a numpy file: {exc}") from None
    if isinstance(data, np.lib.npyio.NpzFile):
        with data:
            arrays = {k: data[k] for k in data.files}
    else:
        arrays = {"": np.asarray(data)}
    if "" in arrays:
        keypoints = np.asarray(arrays[""], dtype=float)
    elif "joint_angles" in arrays or "angles" in arrays:
        angles = np.asarray(arrays.get("joint_angles", arrays.get("angles")), dtype=float)
        if angles.ndim != 2 or angles.shape[1] != 20:
            raise RecordingError(f"{str(item)!r}: joint angles must be (N, 20), got {angles.shape}")
        model = HandModel.default(side="left" if options.side == "left" else "right")
        keypoints = model.forward_batch(np.repeat(np.eye(4)[None], len(angles), 0), angles)
    else:
        raise RecordingError(
            f"{str(item)!r} holds neither keypoints (N, 21, 3) nor joint_angles; has "
            f"{sorted(arrays)}"
        )
    if keypoints.ndim != 3 or keypoints.shape[1:] != (21, 3):
        raise RecordingError(f"{str(item)!r}: keypoints must be (N, 21, 3), got {keypoints.shape}")
    config = config_for(options.robot, options.side)  # type: ignore[arg-type]
    retargeter = build_retargeter(config)
    commands = retargeter.retarget_sequence(keypoints)
    out = stack_commands(commands)
    out.pop("time", None)  # wall time differs run to run; the output must not
    out["joint_names"] = np.array(retargeter.joint_names)
    out["fingers"] = np.array(retargeter.error_labels)
    write_npz(tmp, out)
    return len(commands)


def _export(item: Path, tmp: Path) -> int:
    from handbridge.io.lerobot import export_lerobot

    summary = export_lerobot([item], tmp)
    return summary.frames


def _replay(item: Path, tmp: Path, loops: LoopCache | None) -> tuple[int, str]:
    from handbridge.io.capture import TOPIC_COMMAND, CaptureReader
    from handbridge.io.sources import RecordingSource

    reader = CaptureReader(item)
    recorded = iter(reader.decoded(TOPIC_COMMAND))
    loop = _loop(reader, loops)
    compared = matched = 0
    first_bad: int | None = None
    try:
        for result in loop.pipeline(RecordingSource(item)).run():
            if result.command is None:
                continue
            step = next(recorded, None)
            if step is None:
                break
            compared += 1
            if step[1].replays(result.command):
                matched += 1
            elif first_bad is None:
                first_bad = int(step[1].index)
    finally:
        loop.close()
    record = {
        "capture": item.name,
        "compared": compared,
        "matched": matched,
        "exact": compared > 0 and matched == compared,
        "first_mismatch_index": first_bad,
        "truncated": reader.truncated,
    }
    tmp.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    problem = "" if record["exact"] else f"{matched}/{compared} commands reproduced bit-exactly"
    return compared, problem


WARM_FRAMES = 2
"""Frames of an item a worker runs its stages on before its first task (`warm_up`)."""


def warm_up(
    op: str, item: str, options: TaskOptions | None = None, loops: LoopCache | None = None
) -> float:
    """Load and compile what ``op`` needs in this process, once, before its first task:
    the stages on the first `WARM_FRAMES` frames of ``item`` (track, replay: the capture's
    own loop, whose numba kernels load from the disk cache and whose models load, kept in
    ``loops`` for the tasks), the
    retargeter of ``options`` (retarget) or the dataset writer's libraries (export).
    Nothing is written; an item that cannot be read is left for its task to report.
    Returns the seconds it took [s]."""
    start = time.perf_counter()
    options = options or TaskOptions()
    try:
        if op in ("track", "replay"):
            from handbridge.io.capture import CaptureReader
            from handbridge.io.sources import RecordingSource

            loop = _loop(CaptureReader(Path(item)), loops)
            try:
                for _ in loop.pipeline(RecordingSource(item)).run(max_frames=WARM_FRAMES):
                    pass
            finally:
                loop.close()
        elif op == "retarget":
            from handbridge.hand import HandModel
            from handbridge.retarget import build_retargeter, config_for

            side: Side = "left" if options.side == "left" else "right"
            rest = np.asarray(HandModel.default(side=side).forward_hand(np.zeros(20)))
            retargeter = build_retargeter(config_for(options.robot, side))
            retargeter.retarget_sequence(np.repeat(rest[None], WARM_FRAMES, axis=0))
        else:
            import handbridge.io.lerobot  # noqa: F401 (pyarrow, PyAV)
    except (HandbridgeError, OSError, ValueError, KeyError):
        pass  # the item's own task reports what is wrong with it
    return time.perf_counter() - start


def run_item(
    op: str,
    item: str,
    out_dir: str,
    options: TaskOptions | None = None,
    loops: LoopCache | None = None,
) -> ItemResult:
    """Run ``op`` on ``item``, writing its output under ``out_dir``; never raises for the
    item's own errors (they come back in `ItemResult.error`). ``loops``: the loops this
    process has built for earlier items (track, replay), reused with fresh stages."""
    options = options or TaskOptions()
    final = output_path(op, item, out_dir)
    start = time.perf_counter()
    cpu_start = time.process_time()
    path = Path(item)
    tmp = _temporary(final)
    problem = ""
    frames = 0
    try:
        if not path.exists():
            raise RecordingError(f"item {item!r} does not exist")
        if op != "retarget" and not path.is_file():
            raise RecordingError(f"item {item!r} is not a capture file (.mcap)")
        if op == "track":
            frames = _track(path, tmp, loops)
        elif op == "retarget":
            frames = _retarget(path, tmp, options)
        elif op == "export":
            frames = _export(path, tmp)
        else:
            frames, problem = _replay(path, tmp, loops)
        _publish(tmp, final)
    except (HandbridgeError, OSError, ValueError, KeyError) as exc:
        problem = (
            f"{type(exc).__name__}: {exc}" if not isinstance(exc, HandbridgeError) else str(exc)
        )
    finally:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()
    return ItemResult(
        item=str(item),
        output=str(final),
        status="failed" if problem else "done",
        frames=frames,
        seconds=time.perf_counter() - start,
        cpu_seconds=time.process_time() - cpu_start,
        error=problem,
        worker=os.getpid(),
        peak_rss_mb=_peak_rss_mb(),
    )


def limit_threads(count: int) -> None:
    """Let OpenCV's own thread pool in this process use ``count`` threads: a batch
    worker holds one CPU of the batch, and OpenCV would otherwise start one thread per
    core in every worker (numba's and BLAS's pools are sized by the environment the
    worker starts with: ``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``)."""
    import cv2

    cv2.setNumThreads(count)


__all__ = [
    "LOOP_CACHE_SIZE",
    "OPS",
    "SUFFIXES",
    "WARM_FRAMES",
    "ItemResult",
    "LoopCache",
    "Op",
    "TaskOptions",
    "limit_threads",
    "output_path",
    "run_item",
    "warm_up",
    "write_npz",
]
