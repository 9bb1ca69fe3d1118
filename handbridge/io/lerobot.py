"""Captures to a LeRobot dataset (format v3.0), written with pyarrow and a real video encoder.

One capture becomes one episode; every export (or `--append`) adds one data file, one
video file per camera and one episode-metadata file, as LeRobot's own writer does when a
file is full::

    meta/info.json                  codebase_version "v3.0", fps, robot_type, features,
                                    totals, chunks_size, data_path/video_path templates
    meta/stats.json                 per-feature min/max/mean/std/count/q01..q99
    meta/tasks.parquet              task (the index) -> task_index
    meta/episodes/chunk-000/file-000.parquet   one row per episode: episode_index, tasks,
                                    length, dataset_from/to_index, data/{chunk,file}_index,
                                    videos/<key>/{chunk_index,file_index,from_timestamp,
                                    to_timestamp}, meta/episodes/{chunk,file}_index,
                                    stats/<feature>/<stat>
    meta/handbridge.json            the robot (config name, model, side, joint names) and
                                    which capture each episode came from
    data/chunk-000/file-000.parquet one row per frame (the features below)
    videos/observation.images.left/chunk-000/file-000.mp4   (and .right)

Features (dtype, shape: what):

- ``observation.state``, float32 (42,): wrist position [m] and orientation (quaternion
  w, x, y, z with w >= 0) in the left camera frame, the 20 human joint angles [rad]
  (`JOINT_NAMES`), the 5 tracked fingertips [m] (`state_names` lists them);
- ``observation.hand_valid``, bool: a pose exists for this frame;
- ``action``, float32 (n,): the robot's joint targets [rad], named by robot joint; with a
  floating robot root (a pick scene) first the root's target, position [m] and rotation
  vector [rad] in the simulation's world (``base_x`` .. ``base_rz``), then the joints;
- with a floating robot root, ``observation.state`` goes on with the simulated root
  (``robot.base_x`` .. ``robot.base_rz``, as the action) and joint positions
  (``robot.<joint>`` [rad]): (42 + 6 + nq,);
- ``observation.images.left`` / ``.right``, video (H, W, 3): the camera images (RGB,
  H.264 by default);
- ``timestamp``, float32: ``frame_index / fps`` [s] (LeRobot's clock: uniform frames);
- ``frame_index``, ``episode_index``, ``index``, ``task_index``, int64: position in the
  episode, the episode, position in the dataset, the task.

Frames are the capture's frames that have a robot command (and, with videos, both camera
images). A frame without a hand keeps the last valid state (the first valid one before
any), flagged by ``observation.hand_valid``: a dataset never holds NaN. Actions are the
recorded float64 targets rounded to float32, LeRobot's dtype.

pyarrow and PyAV are optional: the ``[datasets]`` extra.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import ConfigError, RecordingError, check_at_least
from handbridge.io.capture import TOPIC_LEFT_IMAGE, TOPIC_RIGHT_IMAGE, CaptureReader
from handbridge.io.export import DemoArrays, demo_from_capture
from handbridge.io.feature_stats import (
    ImageStats,
    Stats,
    aggregate_stats,
    stats_from_json,
    stats_to_json,
    vector_stats,
)
from handbridge.io.video_encoder import Mp4Writer, VideoConfig, require_av, stream_info

CODEBASE_VERSION = "v3.0"
"""The LeRobot dataset format version written here."""
HANDBRIDGE_FORMAT = "handbridge-lerobot"
HANDBRIDGE_VERSION = 1
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
CAMERA_KEYS: dict[str, str] = {
    "left": "observation.images.left",
    "right": "observation.images.right",
}
"""Camera side -> feature name."""
INDEX_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
"""The features every LeRobot dataset has (LeRobot's ``DEFAULT_FEATURES``)."""


def require_pyarrow() -> Any:
    """``pyarrow.parquet``, or a `RecordingError` naming the extra that installs it."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise RecordingError(
            "LeRobot export needs pyarrow, which is not installed; install the datasets "
            "extra: pip install 'handbridge[datasets]'"
        ) from None
    return pq


def state_names(robot_joints: Sequence[str] | None = None, hands: int = 1) -> list[str]:
    """Names of the entries of ``observation.state``, in order: the 42 of the human hand,
    then, for a capture of a floating robot hand (``robot_joints`` given), the robot's
    root (``robot.base_x`` .. ``robot.base_rz``: position [m], rotation vector [rad],
    world) and joint positions (``robot.<joint>`` [rad]). With two hands (``hands`` 2):
    each hand's 42, the left hand's first, named ``left/...`` and ``right/...``."""
    from handbridge.hand import FINGERS, JOINT_NAMES
    from handbridge.io.export import BASE_ACTIONS

    wrist = [f"wrist.{a}" for a in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    tips = [f"{finger}_tip.{a}" for finger in FINGERS for a in ("x", "y", "z")]
    if hands == 2:
        one = [*wrist, *JOINT_NAMES, *tips]
        return [f"{side}/{name}" for side in ("left", "right") for name in one]
    robot: list[str] = []
    if robot_joints is not None:
        robot = [f"robot.{n}" for n in (*BASE_ACTIONS, *robot_joints)]
    return [*wrist, *JOINT_NAMES, *tips, *robot]


def _robot_joints(demo: DemoArrays) -> tuple[str, ...] | None:
    """The robot joints of the state: the demo's when it records a floating root."""
    return demo.joint_names if "robot_base_pose" in demo.obs else None


def _hands(demo: DemoArrays) -> int:
    """1, or 2 for a two-hand demonstration (its per-hand arrays have a hand axis)."""
    return 2 if demo.obs["hand_valid"].ndim == 2 else 1


@dataclass(frozen=True)
class LeRobotConfig:
    """How captures become a LeRobot dataset."""

    fps: int | None = None
    """Frames per second [1/s]; None: the captures' own rate (median frame interval)."""
    task: str | None = None
    """Task description of every exported episode; None: the capture's ``task`` or
    ``source`` metadata (e.g. the synthetic sequence), else "demonstration"."""
    videos: bool = True
    """Export the camera images as videos (when the captures hold them)."""
    video: VideoConfig = field(default_factory=VideoConfig)
    """Encoder settings of the camera videos."""
    chunks_size: int = 1000
    """Files per chunk folder (LeRobot's default)."""

    def __post_init__(self) -> None:
        if self.fps is not None and not 1 <= self.fps <= 1000:
            raise ConfigError(f"fps must be in 1..1000 [1/s], got {self.fps!r}")
        if self.task is not None and not self.task.strip():
            raise ConfigError("task must be a non-empty description")
        check_at_least(self.chunks_size, 1, "chunks_size")


@dataclass(frozen=True)
class LeRobotSummary:
    """What `export_lerobot` wrote."""

    path: Path
    episodes: int
    """Episodes this export added."""
    frames: int
    """Frames this export added."""
    total_episodes: int
    total_frames: int
    robot: str
    fps: int
    features: tuple[str, ...]
    truncated: tuple[str, ...]
    """Captures that were cut short (exported up to where they end)."""
    appended: bool


@dataclass
class _Episode:
    capture: Path
    demo: DemoArrays
    task: str
    fps: int | None
    image_size: tuple[int, int] | None
    """(width, height) [px] of the capture's images, None without images."""
    rows: np.ndarray | None = None
    """Rows of ``demo`` that made it into the videos (all rows without videos)."""
    image_stats: dict[str, Stats] = field(default_factory=dict)


# --------------------------------------------------------------------------- reading


def _capture_rate(demo: DemoArrays) -> int | None:
    if len(demo.timestamps) < 2:
        return None
    steps = np.diff(demo.timestamps) / np.maximum(np.diff(demo.frame_index), 1)
    step = float(np.median(steps))
    return round(1.0 / step) if step > 0 else None


def _image_size(reader: CaptureReader) -> tuple[int, int] | None:
    for message in reader.messages([TOPIC_LEFT_IMAGE, TOPIC_RIGHT_IMAGE]):
        return int(message.record.get("width", 0)), int(message.record.get("height", 0))
    return None


def _read_episode(path: Path, config: LeRobotConfig) -> _Episode:
    from handbridge.io.capture_pair import is_pair_capture

    reader = CaptureReader(path)
    if is_pair_capture(reader):
        from handbridge.io.export_pair import demo_from_pair_capture

        demo = demo_from_pair_capture(path)
    else:
        demo = demo_from_capture(path)
    meta = reader.metadata
    task = config.task or meta.get("task") or meta.get("source") or "demonstration"
    return _Episode(path, demo, task, _capture_rate(demo), _image_size(reader))


def _state(demo: DemoArrays, capture: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 42) float32 state (+ 6 + nq with a floating robot root) and (N,) hand_valid;
    gaps filled entry by entry.

    An entry missing in a frame (no hand, a tip never seen) holds its last value, or its
    first one before any.
    """
    from scipy.spatial.transform import Rotation

    if _hands(demo) == 2:  # each hand's 42 entries, the left's first; (N, 2) hand_valid
        parts = [
            _state(dataclasses.replace(demo, obs={k: v[:, h] for k, v in demo.obs.items()
                                                   if k != "robot_qpos"}), capture)
            for h in range(2)
        ]  # fmt: skip
        return np.hstack([p[0] for p in parts]), np.stack([p[1] for p in parts], axis=1)
    from handbridge.io.export import base_actions

    n = len(demo.actions)
    valid = demo.obs["hand_valid"].astype(bool)
    names = state_names(_robot_joints(demo))
    state = np.full((n, len(names)), np.nan)
    if valid.any():
        wrist = demo.obs["human_wrist_pose"][valid]  # (V, 4, 4)
        quat = Rotation.from_matrix(wrist[:, :3, :3]).as_quat(scalar_first=True)  # (V, 4)
        quat *= np.where(quat[:, :1] < 0, -1.0, 1.0)
        tips = demo.obs["fingertips"][valid].reshape(-1, 15)
        state[valid, :42] = np.hstack(
            [wrist[:, :3, 3], quat, demo.obs["human_joint_angles"][valid], tips]
        )
    if "robot_base_pose" in demo.obs:
        pose = demo.obs["robot_base_pose"]  # (N, 7), NaN where not recorded
        seen = np.all(np.isfinite(pose), axis=1)
        state[seen, 42:48] = base_actions(pose[seen])
        state[:, 48:] = demo.obs["robot_qpos"]
    finite = np.isfinite(state)  # (N, S)
    empty = np.flatnonzero(~finite.any(axis=0))
    if len(empty):
        missing = [names[i] for i in empty[:4]]
        raise RecordingError(
            f"capture {str(capture)!r} never gives {missing}{' ...' if len(empty) > 4 else ''} "
            "(no frame with a hand pose and tracked tips); nothing to put in observation.state"
        )
    for j in range(state.shape[1]):
        rows = np.flatnonzero(finite[:, j])
        last = np.searchsorted(rows, np.arange(n), side="right") - 1  # last finite row <= k
        state[:, j] = state[rows[np.maximum(last, 0)], j]
    return state.astype(np.float32), valid


# --------------------------------------------------------------------------- dataset meta


def _features(
    demo: DemoArrays, image_size: tuple[int, int] | None, video_info: dict[str, Any]
) -> dict[str, dict[str, Any]]:
    hands = _hands(demo)
    names = state_names(_robot_joints(demo), hands)
    actions = list(demo.action_names or demo.joint_names)  # a floating root's 6-DoF first
    features: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": [len(names)], "names": names},
        "observation.hand_valid": {
            "dtype": "bool",
            "shape": [hands],
            "names": None if hands == 1 else ["left", "right"],
        },
        "action": {"dtype": "float32", "shape": [len(actions)], "names": actions},
    }
    if image_size is not None:
        width, height = image_size
        for key in CAMERA_KEYS.values():
            features[key] = {
                "dtype": "video",
                "shape": [height, width, 3],
                "names": ["height", "width", "channels"],
                "info": dict(video_info.get(key, {})),
            }
    features.update({k: dict(v) for k, v in INDEX_FEATURES.items()})
    return features


@dataclass
class _Existing:
    info: dict[str, Any]
    handbridge: dict[str, Any]
    tasks: list[str]
    episodes: int
    frames: int
    next_file: tuple[int, int]


def _load_existing(root: Path, chunks_size: int) -> _Existing:
    pq = require_pyarrow()
    info_path, hb_path = root / "meta" / "info.json", root / "meta" / "handbridge.json"
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError) as exc:
        raise RecordingError(
            f"cannot append to {str(root)!r}: no readable meta/info.json ({exc})"
        ) from None
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise RecordingError(
            f"cannot append to {str(root)!r}: it is LeRobot format "
            f"{info.get('codebase_version')!r}; this handbridge writes {CODEBASE_VERSION!r}"
        )
    try:
        hb = json.loads(hb_path.read_text())
    except (OSError, ValueError):
        raise RecordingError(
            f"cannot append to {str(root)!r}: it has no meta/handbridge.json (not made by "
            "handbridge export), so its robot cannot be checked"
        ) from None
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pydict()
    order = np.argsort(tasks["task_index"])
    names = [tasks["task"][i] for i in order]
    last = (-1, -1)
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = pq.read_table(path, columns=["data/chunk_index", "data/file_index"]).to_pydict()
        for c, f in zip(table["data/chunk_index"], table["data/file_index"], strict=True):
            last = max(last, (int(c), int(f)))
    if last == (-1, -1):
        next_file = (0, 0)
    elif last[1] + 1 >= chunks_size:
        next_file = (last[0] + 1, 0)
    else:
        next_file = (last[0], last[1] + 1)
    return _Existing(
        info, hb, names, int(info["total_episodes"]), int(info["total_frames"]), next_file
    )


def _check_compatible(
    root: Path, existing: _Existing, episode: _Episode, fps: int, features: dict[str, Any]
) -> None:
    hb = existing.handbridge
    demo = episode.demo
    if hb.get("robot") != demo.robot or list(hb.get("joint_names", [])) != list(demo.joint_names):
        raise RecordingError(
            f"capture {str(episode.capture)!r} is of robot {demo.robot!r} "
            f"({len(demo.joint_names)} joints) but dataset {str(root)!r} holds robot "
            f"{hb.get('robot')!r} ({len(hb.get('joint_names', []))} joints); a dataset "
            "holds one robot: export this capture to another dataset"
        )
    have_fps = int(existing.info["fps"])
    for what, rate in (("would be exported", fps), ("was captured", episode.fps)):
        if rate is not None and rate != have_fps:
            raise RecordingError(
                f"capture {str(episode.capture)!r} {what} at {rate} fps but dataset "
                f"{str(root)!r} runs at {have_fps} fps; export it to another dataset"
            )
    have = existing.info["features"]
    for key, want in features.items():
        old = have.get(key)
        if old is None or old.get("dtype") != want["dtype"] or old.get("shape") != want["shape"]:
            raise RecordingError(
                f"capture {str(episode.capture)!r} gives feature {key!r} as "
                f"{want['dtype']} {want['shape']}, dataset {str(root)!r} has "
                f"{None if old is None else (old.get('dtype'), old.get('shape'))}"
            )
    missing = sorted(set(have) - set(features))
    if missing:
        raise RecordingError(
            f"capture {str(episode.capture)!r} lacks the dataset's features {missing} "
            "(a capture without camera images cannot join a dataset with videos)"
        )


# --------------------------------------------------------------------------- writing


def _encode_videos(
    episodes: Sequence[_Episode], root: Path, chunk: tuple[int, int], fps: int, config: VideoConfig
) -> dict[str, dict[str, Any]]:
    """Encode every episode's camera images into one MP4 per camera; per-episode rows."""
    require_av()
    size = episodes[0].image_size
    assert size is not None
    writers: dict[str, Mp4Writer] = {}
    paths: dict[str, Path] = {}
    try:
        for side, key in CAMERA_KEYS.items():
            place = {"chunk_index": chunk[0], "file_index": chunk[1]}
            path = root / VIDEO_PATH.format(video_key=key, **place)
            path.parent.mkdir(parents=True, exist_ok=True)
            paths[key] = path.with_name(path.name + ".part.mp4")
            writers[side] = Mp4Writer(paths[key], size[0], size[1], fps, config)
        for episode in episodes:
            row_of = {int(i): k for k, i in enumerate(episode.demo.frame_index)}
            stats = {side: ImageStats() for side in CAMERA_KEYS}
            kept: list[int] = []
            for frame in CaptureReader(episode.capture).frames():
                k = row_of.get(int(frame.index))
                if k is None or (kept and k <= kept[-1]):
                    continue
                for side, image in (("left", frame.left), ("right", frame.right)):
                    rgb = np.ascontiguousarray(image[:, :, ::-1])
                    writers[side].write(rgb)
                    stats[side].add(rgb)
                kept.append(k)
            if not kept:
                raise RecordingError(
                    f"capture {str(episode.capture)!r} has no camera image pair on its "
                    "commanded frames; export it with --no-videos"
                )
            episode.rows = np.asarray(kept, dtype=np.int64)
            episode.image_stats = {CAMERA_KEYS[s]: st.stats() for s, st in stats.items()}
    finally:
        for writer in writers.values():
            writer.close()
    info = {}
    for key, part in paths.items():
        part.replace(part.with_name(part.name.removesuffix(".part.mp4")))
        info[key] = stream_info(part.with_name(part.name.removesuffix(".part.mp4")))
    return info


def _write_parquet(table: Any, path: Path) -> None:
    pq = require_pyarrow()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    pq.write_table(table, tmp, compression="snappy")
    tmp.replace(path)


def _write_json(record: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)


def _tasks_table(tasks: Sequence[str]) -> Any:
    """``meta/tasks.parquet``: the task strings as the (pandas) index, task_index column."""
    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("task", pa.string())],
        metadata={b"pandas": json.dumps(pandas_meta).encode()},
    )
    return pa.table({"task_index": list(range(len(tasks))), "task": list(tasks)}, schema=schema)


def _vector_column(values: np.ndarray, dtype: Any) -> Any:
    import pyarrow as pa

    flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=dtype)
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])


def _data_table(
    episode: _Episode, episode_index: int, start: int, task_index: int, fps: int
) -> tuple[Any, dict[str, Stats]]:
    import pyarrow as pa

    demo = episode.demo
    rows = episode.rows if episode.rows is not None else np.arange(len(demo.actions))
    state, valid = _state(demo, episode.capture)
    state, valid = state[rows], valid[rows]
    action = demo.actions[rows].astype(np.float32)
    n = len(rows)
    frame_index = np.arange(n, dtype=np.int64)
    timestamp = (frame_index / fps).astype(np.float32)
    columns = {
        "observation.state": _vector_column(state, pa.float32()),
        "observation.hand_valid": (
            pa.array(valid, type=pa.bool_())
            if valid.ndim == 1
            else _vector_column(valid, pa.bool_())
        ),
        "action": _vector_column(action, pa.float32()),
        "timestamp": pa.array(timestamp, type=pa.float32()),
        "frame_index": pa.array(frame_index, type=pa.int64()),
        "episode_index": pa.array(np.full(n, episode_index, np.int64), type=pa.int64()),
        "index": pa.array(start + frame_index, type=pa.int64()),
        "task_index": pa.array(np.full(n, task_index, np.int64), type=pa.int64()),
    }
    stats = {
        "observation.state": vector_stats(state),
        "observation.hand_valid": vector_stats(valid),
        "action": vector_stats(action),
        "timestamp": vector_stats(timestamp),
        "frame_index": vector_stats(frame_index),
        "episode_index": vector_stats(np.full(n, episode_index)),
        "index": vector_stats(start + frame_index),
        "task_index": vector_stats(np.full(n, task_index)),
        **episode.image_stats,
    }
    return pa.table(columns), stats


def _dataset_stats(root: Path, features: dict[str, Any]) -> dict[str, Stats]:
    """Exact stats of the numeric features over every data file; videos aggregated."""
    import pyarrow as pa

    pq = require_pyarrow()
    numeric = [k for k, v in features.items() if v["dtype"] != "video"]
    files = sorted((root / "data").glob("*/*.parquet"))
    tables = [pq.read_table(path, columns=numeric) for path in files]
    data = pa.concat_tables(tables)
    out: dict[str, Stats] = {}
    for key in numeric:
        column = data.column(key).combine_chunks()
        if isinstance(column.type, pa.FixedSizeListType):
            values = column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), -1)
        else:
            values = column.to_numpy(zero_copy_only=False)
        out[key] = vector_stats(values)
    videos = [k for k, v in features.items() if v["dtype"] == "video"]
    if videos:
        parts: dict[str, list[Stats]] = {k: [] for k in videos}
        for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
            episodes = pq.read_table(path).to_pylist()
            for row in episodes:
                for key in videos:
                    prefix = f"stats/{key}/"
                    record = {
                        name.removeprefix(prefix): value
                        for name, value in row.items()
                        if name.startswith(prefix)
                    }
                    parts[key].append(stats_from_json({key: record})[key])
        for key in videos:
            out[key] = aggregate_stats(parts[key])
    return out


def export_lerobot(
    captures: Sequence[str | Path],
    out: str | Path,
    *,
    append: bool = False,
    overwrite: bool = False,
    config: LeRobotConfig | None = None,
) -> LeRobotSummary:
    """Write captures as a LeRobot v3.0 dataset folder (layout in the module docstring).

    Everything is checked before anything is written; a new dataset is built under
    ``OUT.part`` and renamed into place; an append writes new files only, then the
    metadata (``meta/info.json`` last).

    Args:
        captures: ``.mcap`` captures, one episode each, all of one robot.
        out: the dataset folder.
        append: add the captures as new episodes of the existing dataset ``out``.
        overwrite: replace an existing dataset (without ``append``).
        config: fps, task, video settings.

    Raises:
        RecordingError: no captures, an existing output (without ``append`` or
            ``overwrite``), captures of another robot or joint order than the others or
            than the dataset (says which), another frame rate or image size, a capture
            without commands, pyarrow or PyAV missing (names the extra).
    """
    config = config or LeRobotConfig()
    out = Path(out)
    if not captures:
        raise RecordingError("no captures given to export")
    require_pyarrow()
    if append and overwrite:
        raise RecordingError("choose --append or --overwrite, not both")
    if append and not out.is_dir():
        raise RecordingError(f"cannot append: dataset {str(out)!r} does not exist")
    if not append and out.exists() and not overwrite:
        raise RecordingError(
            f"dataset {str(out)!r} already exists; choose another name, --append to add "
            "episodes, or --overwrite"
        )
    existing = _load_existing(out, config.chunks_size) if append else None
    episodes = [_read_episode(Path(c), config) for c in captures]
    first = episodes[0]
    for episode in episodes:
        d = episode.demo
        if (d.robot, d.joint_names) != (first.demo.robot, first.demo.joint_names):
            raise RecordingError(
                f"capture {str(episode.capture)!r} is of robot {d.robot!r} with "
                f"{len(d.joint_names)} joints, the first of {first.demo.robot!r} with "
                f"{len(first.demo.joint_names)}; a dataset holds one robot"
            )
        if _features(d, None, {}) != _features(first.demo, None, {}):
            raise RecordingError(
                f"capture {str(episode.capture)!r} gives actions {list(d.action_names)[:3]} "
                f"... and a robot root {_robot_joints(d) is not None}, the first capture "
                f"{list(first.demo.action_names)[:3]} ... and "
                f"{_robot_joints(first.demo) is not None}: a dataset holds one kind of "
                "capture (floating robot root or fixed)"
            )
    fps = config.fps
    if fps is None and existing is not None:
        fps = int(existing.info["fps"])
    if fps is None:
        rates = {e.capture: e.fps for e in episodes if e.fps is not None}
        if not rates:
            raise RecordingError("the captures are too short to tell their frame rate; give --fps")
        fps = next(iter(rates.values()))
        for capture, rate in rates.items():
            if rate != fps:
                raise RecordingError(
                    f"capture {str(capture)!r} runs at {rate} fps, {str(first.capture)!r} at "
                    f"{fps}; give --fps or export them to separate datasets"
                )
    videos = config.videos and (
        any(e.image_size for e in episodes)
        if existing is None
        else any(v.get("dtype") == "video" for v in existing.info["features"].values())
    )
    if videos:
        for episode in episodes:
            if episode.image_size is None:
                raise RecordingError(
                    f"capture {str(episode.capture)!r} holds no camera images but the dataset "
                    "has camera videos; export it with --no-videos or to another dataset"
                )
            if episode.image_size != first.image_size:
                raise RecordingError(
                    f"capture {str(episode.capture)!r} has {episode.image_size} px images, "
                    f"{str(first.capture)!r} {first.image_size}; one image size per dataset"
                )
    features = _features(first.demo, first.image_size if videos else None, {})
    for episode in episodes:
        if existing is not None:
            _check_compatible(out, existing, episode, fps, features)
        _state(episode.demo, episode.capture)  # no hand pose at all: refused before writing

    root = out if append else out.with_name(out.name + ".part")
    if not append:
        shutil.rmtree(root, ignore_errors=True)
        (root / "meta").mkdir(parents=True)
    try:
        summary = _write(root, out, episodes, existing, features, fps, videos, config)
    except BaseException:
        if not append:
            shutil.rmtree(root, ignore_errors=True)
        raise
    if not append:
        if out.exists():
            shutil.rmtree(out)
        root.rename(out)
    return summary


def _write(
    root: Path,
    out: Path,
    episodes: Sequence[_Episode],
    existing: _Existing | None,
    features: dict[str, dict[str, Any]],
    fps: int,
    videos: bool,
    config: LeRobotConfig,
) -> LeRobotSummary:
    import pyarrow as pa

    chunk = existing.next_file if existing else (0, 0)
    if videos:
        video_info = _encode_videos(episodes, root, chunk, fps, config.video)
        if existing is None:
            features = _features(episodes[0].demo, episodes[0].image_size, video_info)
        else:
            features = existing.info["features"]
    tasks = list(existing.tasks) if existing else []
    start_episode = existing.episodes if existing else 0
    start_frame = existing.frames if existing else 0
    tables, rows = [], []
    frame = start_frame
    for k, episode in enumerate(episodes):
        if episode.task not in tasks:
            tasks.append(episode.task)
        index = start_episode + k
        table, stats = _data_table(episode, index, frame, tasks.index(episode.task), fps)
        n = table.num_rows
        row: dict[str, Any] = {
            "episode_index": index,
            "tasks": [episode.task],
            "length": n,
            "data/chunk_index": chunk[0],
            "data/file_index": chunk[1],
            "dataset_from_index": frame,
            "dataset_to_index": frame + n,
        }
        if videos:
            t0 = (frame - start_frame) / fps
            for key in CAMERA_KEYS.values():
                row[f"videos/{key}/chunk_index"] = chunk[0]
                row[f"videos/{key}/file_index"] = chunk[1]
                row[f"videos/{key}/from_timestamp"] = t0
                row[f"videos/{key}/to_timestamp"] = t0 + n / fps
        row["meta/episodes/chunk_index"] = chunk[0]
        row["meta/episodes/file_index"] = chunk[1]
        for key, s in stats_to_json(stats).items():
            for stat, value in s.items():
                row[f"stats/{key}/{stat}"] = value
        tables.append(table)
        rows.append(row)
        frame += n
    place = {"chunk_index": chunk[0], "file_index": chunk[1]}
    _write_parquet(pa.concat_tables(tables), root / DATA_PATH.format(**place))
    _write_parquet(pa.Table.from_pylist(rows), root / EPISODES_PATH.format(**place))
    _write_parquet(_tasks_table(tasks), root / "meta" / "tasks.parquet")
    _write_json(stats_to_json(_dataset_stats(root, features)), root / "meta" / "stats.json")

    demo = episodes[0].demo
    meta = CaptureReader(episodes[0].capture).metadata
    hb: dict[str, Any] = (
        existing.handbridge
        if existing
        else {
            "format": HANDBRIDGE_FORMAT,
            "version": HANDBRIDGE_VERSION,
            "robot": demo.robot,
            "robot_model": meta.get("robot_model", ""),
            "side": demo.side,
            "joint_names": list(demo.joint_names),
            "state_names": state_names(_robot_joints(demo), _hands(demo)),
            "episodes": [],
        }
    )
    hb["episodes"] = [
        *hb.get("episodes", []),
        *(
            {
                "episode_index": start_episode + k,
                "capture": e.capture.name,
                "truncated": e.demo.truncated or "",
            }
            for k, e in enumerate(episodes)
        ),
    ]
    _write_json(hb, root / "meta" / "handbridge.json")
    total_episodes = start_episode + len(episodes)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": demo.robot,
        "total_episodes": total_episodes,
        "total_frames": frame,
        "total_tasks": len(tasks),
        "chunks_size": config.chunks_size if existing is None else existing.info["chunks_size"],
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{total_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if videos else None,
        "features": features,
    }
    _write_json(info, root / "meta" / "info.json")
    return LeRobotSummary(
        path=out,
        episodes=len(episodes),
        frames=frame - start_frame,
        total_episodes=total_episodes,
        total_frames=frame,
        robot=demo.robot,
        fps=fps,
        features=tuple(features),
        truncated=tuple(str(e.capture) for e in episodes if e.demo.truncated),
        appended=existing is not None,
    )


__all__ = [
    "CAMERA_KEYS",
    "CODEBASE_VERSION",
    "DATA_PATH",
    "EPISODES_PATH",
    "INDEX_FEATURES",
    "VIDEO_PATH",
    "LeRobotConfig",
    "LeRobotSummary",
    "export_lerobot",
    "state_names",
]
