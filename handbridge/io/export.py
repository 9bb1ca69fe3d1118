"""Captures to a robot-learning dataset: robomimic-style HDF5.

Layout (one file, any number of captures, one group per demonstration)::

    data/                       attrs: total (samples), env_args (JSON), format, version
      demo_0/                   attrs: num_samples, capture (file name), truncated
        actions     (n, na)     robot targets, `robot/action_names` order: with a floating
                                base the root pose first (position [m] x y z and rotation
                                vector [rad] rx ry rz, world frame), then the joint
                                targets [rad] in `robot/joint_names` order
        rewards     (n,)        zeros (demonstrations carry no reward)
        dones       (n,)        1 at the last sample
        timestamps  (n,)        frame time [s]
        frame_index (n,)        frame index in the capture
        obs/
          human_wrist_pose  (n, 4, 4)  hand_to_left-camera [m] (NaN where no hand)
          human_joint_angles (n, 20)   [rad], `hand/joint_names` order (NaN where no hand)
          fingertips        (n, 5, 3)  tracked tips, left camera frame [m] (NaN unseen)
          fingertips_seen   (n, 5)     bool
          hand_valid        (n,)       bool: a pose exists for this sample
          command_held      (n,)       bool: the command was held (tracking lost)
          robot_qpos        (n, nq)    simulated joint positions [rad] (if recorded)
          robot_base_pose   (n, 7)     simulated floating root, position [m] + quaternion
                                       (w, x, y, z), world (if recorded; NaN where not)
      demo_1/ ...
    robot/                      attrs: name, side, source
      joint_names, action_names, limits (nq, 2), model_xml (the MJCF, as text)
    hand/
      joint_names

Samples are the frames that have a robot command; poses and observations are joined to
them by frame index. The robot model is looked up by the robot (config) name recorded in
the commands among the shipped retarget configs, never as a path read from the file.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import HandbridgeError, RecordingError
from handbridge.io.capture import (
    TOPIC_COMMAND,
    TOPIC_OBSERVATION,
    TOPIC_POSE,
    TOPIC_STATE,
    CaptureReader,
)

log = logging.getLogger(__name__)

EXPORT_FORMAT = "handbridge-robomimic"
EXPORT_VERSION = 1


@dataclass(frozen=True)
class DemoArrays:
    """One demonstration, as arrays (see the module docstring for shapes and units)."""

    actions: np.ndarray
    timestamps: np.ndarray
    frame_index: np.ndarray
    obs: dict[str, np.ndarray]
    joint_names: tuple[str, ...]
    robot: str
    side: str
    truncated: str | None
    action_names: tuple[str, ...] = ()
    """Names of the action columns (empty: the joint names)."""


BASE_ACTIONS: tuple[str, ...] = ("base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz")
"""The floating base's action columns: root position [m] and rotation vector [rad]."""


def base_actions(poses: np.ndarray) -> np.ndarray:
    """(n, 6) position + rotation vector of (n, 7) position + quaternion (w, x, y, z)."""
    q = poses[:, 3:] * np.where(poses[:, 3:4] < 0, -1.0, 1.0)  # w >= 0: angles <= pi
    s = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return np.hstack([poses[:, :3], q[:, 1:] * scale[:, None]])


@dataclass(frozen=True)
class ExportSummary:
    """What `export_hdf5` wrote."""

    path: Path
    demos: int
    samples: int
    robot: str
    truncated: tuple[str, ...]
    """Captures that were cut short (exported up to where they end)."""


def _nan(shape: tuple[int, ...]) -> np.ndarray:
    return np.full(shape, np.nan)


def human_arrays(
    wrist: np.ndarray,
    angles: np.ndarray,
    tips: np.ndarray,
    seen: np.ndarray,
    valid: np.ndarray,
    held: np.ndarray,
) -> dict[str, np.ndarray]:
    """The human hand's arrays of a demonstration's ``obs`` group, by their names in the
    file: wrist pose (4, 4), joint angles [rad], fingertips [m] and their seen flags,
    whether the hand was there, whether the command was held; each (T, ...) for one
    hand, (T, 2, ...) for two (`handbridge.io.export_pair`)."""
    return {
        "human_wrist_pose": wrist,
        "human_joint_angles": angles,
        "fingertips": tips,
        "fingertips_seen": seen,
        "hand_valid": valid,
        "command_held": held,
    }


def demo_from_capture(path: str | Path) -> DemoArrays:
    """Read one capture into the arrays of a demonstration.

    Raises:
        RecordingError: the capture has no robot commands, or commands of several robots.
    """
    reader = CaptureReader(path)
    pairs = list(reader.decoded(TOPIC_COMMAND))
    truncated = reader.truncated
    commands = [value for _, value in pairs]
    if not commands:
        raise RecordingError(f"capture {str(path)!r} holds no robot commands; nothing to export")
    names = tuple(commands[0].joint_names)
    robots = {c.robot for c in commands}
    if len(robots) != 1 or any(tuple(c.joint_names) != names for c in commands):
        raise RecordingError(
            f"capture {str(path)!r} mixes robots or joint orders ({sorted(robots)}); "
            "export one robot per dataset"
        )
    index = np.array([message.sequence for message, _ in pairs], dtype=np.int64)
    row = {int(i): k for k, i in enumerate(index)}
    n = len(commands)
    actions = np.stack([np.asarray(c.q, dtype=np.float64) for c in commands])
    action_names: tuple[str, ...] = names
    if all(c.base_pose.size == 7 for c in commands):  # a floating base: wrist 6-DoF first
        base = np.stack([np.asarray(c.base_pose, dtype=np.float64) for c in commands])
        actions = np.hstack([base_actions(base), actions])
        action_names = (*BASE_ACTIONS, *names)
    held = np.array([bool(c.held) for c in commands])
    timestamps = np.array([message.t for message, _ in pairs])
    wrist, angles, valid = _nan((n, 4, 4)), _nan((n, 20)), np.zeros(n, bool)
    for message, pose in reader.decoded(TOPIC_POSE):
        k = row.get(message.sequence)
        if k is not None:
            wrist[k], angles[k], valid[k] = pose.wrist_pose, pose.angles, True
    tips, seen = _nan((n, 5, 3)), np.zeros((n, 5), bool)
    for message, obs in reader.decoded(TOPIC_OBSERVATION):
        k = row.get(message.sequence)
        if k is not None and obs.has_hand:
            tips[k], seen[k] = obs.tips, obs.tips_seen
    obs_arrays = human_arrays(wrist, angles, tips, seen, valid, held)
    qpos = _nan((n, len(names)))
    base_pose = _nan((n, 7))
    any_state = any_base = False
    for message, state in reader.decoded(TOPIC_STATE):
        k = row.get(message.sequence)
        if k is not None:
            qpos[k] = _qpos_by_name(state, names)
            any_state = True
            if state.base_pose.size == 7:
                base_pose[k] = state.base_pose
                any_base = True
    if any_state:
        obs_arrays["robot_qpos"] = qpos
    if any_base:
        obs_arrays["robot_base_pose"] = base_pose
    side = reader.metadata.get("side", "right")
    return DemoArrays(
        actions=actions,
        timestamps=timestamps,
        frame_index=index,
        obs=obs_arrays,
        joint_names=names,
        robot=next(iter(robots)),
        side=side,
        truncated=truncated,
        action_names=action_names,
    )


def _qpos_by_name(state: Any, names: tuple[str, ...]) -> np.ndarray:
    by_name = dict(zip(state.joint_names, np.asarray(state.qpos, dtype=float), strict=False))
    return np.array([by_name.get(name, np.nan) for name in names])


def _robot_group(h5: Any, robot: str, side: str, joint_names: Sequence[str]) -> None:
    import h5py

    group = h5.create_group("robot")
    group.attrs["name"] = robot
    group.attrs["side"] = side
    group.create_dataset("joint_names", data=np.array(joint_names, dtype=h5py.string_dtype()))
    try:
        from handbridge.retarget.config import load_config
        from handbridge.retarget.registry import shipped_configs

        configs = shipped_configs()
        if robot not in configs:  # a name from the capture, looked up, never a path
            raise RecordingError(
                f"robot {robot!r} has no shipped config; known: {', '.join(sorted(configs))}"
            )
        hand = load_config(configs[robot]).build_robot()
    except HandbridgeError as exc:
        log.warning("robot model %r not stored in the dataset: %s", robot, exc)
        group.attrs["source"] = ""
        return
    group.attrs["source"] = hand.source
    group.create_dataset("limits", data=np.asarray(hand.limits, dtype=np.float64))
    group.create_dataset("model_xml", data=hand.spec.to_xml(), dtype=h5py.string_dtype())


def export_hdf5(
    captures: Sequence[str | Path], out: str | Path, *, overwrite: bool = False
) -> ExportSummary:
    """Write captures as a robomimic-style HDF5 dataset (layout in the module docstring).

    Args:
        captures: ``.mcap`` captures, one demonstration each, all of one robot.
        out: the ``.hdf5`` file to write.
        overwrite: replace an existing file.

    Raises:
        RecordingError: no captures, an existing output, captures of different robots or
            joint orders, a capture without commands.
    """
    out = Path(out)
    check_export_target(captures, out, overwrite=overwrite)
    demos = [demo_from_capture(c) for c in captures]
    first = demos[0]
    for path, demo in zip(captures, demos, strict=True):
        if (demo.robot, demo.joint_names, demo.action_names) != (
            first.robot,
            first.joint_names,
            first.action_names,
        ):
            raise RecordingError(
                f"capture {str(path)!r} is of robot {demo.robot!r} with {len(demo.joint_names)} "
                f"joints, the first of {first.robot!r} with {len(first.joint_names)}; a "
                "dataset holds one robot"
            )
    from handbridge.hand import JOINT_NAMES

    return write_export(out, captures, demos, lambda tmp: _write(tmp, captures, demos, JOINT_NAMES))


def check_export_target(captures: Sequence[str | Path], out: Path, *, overwrite: bool) -> None:
    """Raise `RecordingError` if there are no captures or `out` exists (not overwriting)."""
    if not captures:
        raise RecordingError("no captures given to export")
    if out.exists() and not overwrite:
        raise RecordingError(
            f"dataset {str(out)!r} already exists; choose another name or overwrite"
        )


def write_export(
    out: Path,
    captures: Sequence[str | Path],
    demos: Sequence[DemoArrays],
    write: Callable[[Path], None],
) -> ExportSummary:
    """Run `write` on a ``.part`` file beside `out`, then move it onto `out` (removed if
    `write` fails); the summary of the dataset."""
    tmp = out.with_name(out.name + ".part")
    try:
        write(tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(out)
    total = sum(len(d.actions) for d in demos)
    truncated = tuple(str(c) for c, d in zip(captures, demos, strict=True) if d.truncated)
    return ExportSummary(out, len(demos), total, demos[0].robot, truncated)


def write_demo_groups(
    data: Any,
    captures: Sequence[str | Path],
    demos: Sequence[DemoArrays],
    env_kwargs: dict[str, Any],
) -> None:
    """Write one ``demo_<k>`` group per demo into the HDF5 group `data`, then its
    ``total``, ``format``, ``version`` and ``env_args`` (with `env_kwargs`) attributes."""
    first = demos[0]
    total = 0
    for k, (path, demo) in enumerate(zip(captures, demos, strict=True)):
        g = data.create_group(f"demo_{k}")
        n = len(demo.actions)
        g.attrs["num_samples"] = n
        g.attrs["capture"] = Path(path).name
        g.attrs["truncated"] = demo.truncated or ""
        g.create_dataset("actions", data=demo.actions)
        g.create_dataset("rewards", data=np.zeros(n))
        dones = np.zeros(n, dtype=np.int64)
        dones[-1] = 1
        g.create_dataset("dones", data=dones)
        g.create_dataset("timestamps", data=demo.timestamps)
        g.create_dataset("frame_index", data=demo.frame_index)
        obs = g.create_group("obs")
        for key, value in demo.obs.items():
            obs.create_dataset(key, data=value)
        total += n
    data.attrs["total"] = total
    data.attrs["format"] = EXPORT_FORMAT
    data.attrs["version"] = EXPORT_VERSION
    data.attrs["env_args"] = json.dumps(
        {
            "env_name": f"handbridge-{first.robot}",
            "type": "handbridge",
            "env_kwargs": env_kwargs,
        }
    )


def _write(
    tmp: Path,
    captures: Sequence[str | Path],
    demos: Sequence[DemoArrays],
    hand_joint_names: Sequence[str],
) -> None:
    import h5py

    first = demos[0]
    with h5py.File(tmp, "w") as h5:
        data = h5.create_group("data")
        write_demo_groups(data, captures, demos, {"robot": first.robot, "side": first.side})
        _robot_group(h5, first.robot, first.side, first.joint_names)
        h5["robot"].create_dataset(
            "action_names",
            data=np.array(first.action_names or first.joint_names, dtype=h5py.string_dtype()),
        )
        hand = h5.create_group("hand")
        hand.create_dataset(
            "joint_names", data=np.array(hand_joint_names, dtype=h5py.string_dtype())
        )


__all__ = [
    "BASE_ACTIONS",
    "EXPORT_FORMAT",
    "EXPORT_VERSION",
    "DemoArrays",
    "ExportSummary",
    "base_actions",
    "check_export_target",
    "demo_from_capture",
    "export_hdf5",
    "human_arrays",
    "write_demo_groups",
    "write_export",
]
