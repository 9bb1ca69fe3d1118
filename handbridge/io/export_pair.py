"""Two-hand captures to a robomimic-style HDF5 dataset: both hands' actions per sample.

The layout of `handbridge.io.export` with a robot pair (hand 0 the user's left hand)::

    data/demo_k/
      actions      (n, na_left + na_right)  the left robot's action columns, then the
                   right's (each: root position [m] + rotation vector [rad], then its
                   joint targets [rad]), names in robot/action_names ("left/base_x"...)
      rewards, dones, timestamps, frame_index     as for one hand
      obs/
        human_wrist_pose   (n, 2, 4, 4)  hand axis after time (NaN where that hand is not)
        human_joint_angles (n, 2, 20)
        fingertips         (n, 2, 5, 3),  fingertips_seen (n, 2, 5)
        hand_valid (n, 2),  command_held (n, 2)
        robot_qpos         (n, nq_left + nq_right)  simulated, robot/joint_names order
    robot/      attrs: name ("<left>+<right>"), side "both", hand_sides
      joint_names ("left/<joint>", "right/<joint>"), action_names
      left/, right/   attrs: name, side; joint_names, limits, model_xml (shipped configs)
    hand/joint_names

Samples are the frames with both hands' commands.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import HandbridgeError, RecordingError
from handbridge.io.capture import CaptureReader
from handbridge.io.capture_pair import SIDES, is_pair_capture, pair_commands, topic
from handbridge.io.export import (
    BASE_ACTIONS,
    DemoArrays,
    ExportSummary,
    base_actions,
    check_export_target,
    human_arrays,
    write_demo_groups,
    write_export,
)


def _hand_actions(commands: Sequence[Any]) -> tuple[np.ndarray, tuple[str, ...]]:
    names = tuple(commands[0].joint_names)
    q = np.stack([np.asarray(c.q, dtype=np.float64) for c in commands])
    if all(c.base_pose.size == 7 for c in commands):
        base = np.stack([np.asarray(c.base_pose, dtype=np.float64) for c in commands])
        return np.hstack([base_actions(base), q]), (*BASE_ACTIONS, *names)
    return q, names


def demo_from_pair_capture(path: str | Path) -> DemoArrays:
    """One two-hand capture as the arrays of a demonstration (module docstring).

    Raises:
        RecordingError: not a two-hand capture, or no frame with both commands.
    """
    from handbridge.hand.pose import HandPose
    from handbridge.sim.state import SimState
    from handbridge.vision.observation import HandObservation

    reader = CaptureReader(path)
    if not is_pair_capture(reader):
        raise RecordingError(f"capture {str(path)!r} holds one hand; export it without --hands 2")
    pairs = list(pair_commands(reader))
    if not pairs:
        raise RecordingError(f"capture {str(path)!r} holds no robot commands; nothing to export")
    n = len(pairs)
    index = np.array([b.index for _, b in pairs], dtype=np.int64)
    row = {int(i): k for k, i in enumerate(index)}
    actions, names, joints = [], [], []
    for h, side in enumerate(SIDES):
        a, an = _hand_actions([p[h] for p in pairs])
        actions.append(a)
        names += [f"{side}/{x}" for x in an]
        joints += [f"{side}/{x}" for x in pairs[0][h].joint_names]
    wrist, angles = np.full((n, 2, 4, 4), np.nan), np.full((n, 2, 20), np.nan)
    valid = np.zeros((n, 2), bool)
    tips, seen = np.full((n, 2, 5, 3), np.nan), np.zeros((n, 2, 5), bool)
    qpos = np.full((n, len(joints)), np.nan)
    times = np.full(n, np.nan)
    any_state = False
    offset = 0
    for h, side in enumerate(SIDES):
        for m in reader.messages([topic("pose", side)]):
            k = row.get(m.sequence)
            if k is not None:
                pose = HandPose.from_record(m.record)
                wrist[k, h], angles[k, h], valid[k, h] = pose.wrist_pose, pose.angles, True
        for m in reader.messages([topic("observation", side)]):
            k = row.get(m.sequence)
            if k is not None:
                times[k] = m.t
                obs = HandObservation.from_record(m.record)
                if obs.has_hand:
                    tips[k, h], seen[k, h] = obs.tips, obs.tips_seen
        hand_joints = tuple(pairs[0][h].joint_names)
        for m in reader.messages([topic("state", side)]):
            k = row.get(m.sequence)
            if k is not None:
                state = SimState.from_record(m.record)
                by_name = dict(zip(state.joint_names, np.asarray(state.qpos), strict=False))
                qpos[k, offset : offset + len(hand_joints)] = [
                    by_name.get(j, np.nan) for j in hand_joints
                ]
                any_state = True
        offset += len(hand_joints)
    held = np.array([[c.held for c in p] for p in pairs])
    obs_arrays = human_arrays(wrist, angles, tips, seen, valid, held)
    if any_state:
        obs_arrays["robot_qpos"] = qpos
    return DemoArrays(
        actions=np.hstack(actions),
        timestamps=times,
        frame_index=index,
        obs=obs_arrays,
        joint_names=tuple(joints),
        robot="+".join(c.robot for c in pairs[0]),
        side="both",
        truncated=reader.truncated,
        action_names=tuple(names),
    )


def _robot_groups(h5: Any, demo: DemoArrays, robots: Sequence[str]) -> None:
    import h5py

    from handbridge.retarget.config import load_config
    from handbridge.retarget.registry import shipped_configs

    strings = h5py.string_dtype()
    group = h5.create_group("robot")
    group.attrs["name"] = demo.robot
    group.attrs["side"] = "both"
    group.attrs["hand_sides"] = json.dumps(list(SIDES))
    group.create_dataset("joint_names", data=np.array(demo.joint_names, dtype=strings))
    group.create_dataset("action_names", data=np.array(demo.action_names, dtype=strings))
    configs = shipped_configs()
    for side, robot in zip(SIDES, robots, strict=True):
        sub = group.create_group(side)
        sub.attrs["name"] = robot
        sub.attrs["side"] = side
        names = [j.split("/", 1)[1] for j in demo.joint_names if j.startswith(side + "/")]
        sub.create_dataset("joint_names", data=np.array(names, dtype=strings))
        if robot not in configs:  # a name from the capture, looked up, never a path
            sub.attrs["source"] = ""
            continue
        try:
            hand = load_config(configs[robot]).build_robot()
        except HandbridgeError:
            sub.attrs["source"] = ""
            continue
        sub.attrs["source"] = hand.source
        sub.create_dataset("limits", data=np.asarray(hand.limits, dtype=np.float64))
        sub.create_dataset("model_xml", data=hand.spec.to_xml(), dtype=strings)


def export_pair_hdf5(
    captures: Sequence[str | Path], out: str | Path, *, overwrite: bool = False
) -> ExportSummary:
    """Write two-hand captures as one HDF5 dataset (module docstring).

    Raises:
        RecordingError: no captures, an existing output, a one-hand capture, captures of
            different robot pairs.
    """
    out = Path(out)
    check_export_target(captures, out, overwrite=overwrite)
    demos = [demo_from_pair_capture(c) for c in captures]
    first = demos[0]
    for path, demo in zip(captures, demos, strict=True):
        if (demo.robot, demo.action_names) != (first.robot, first.action_names):
            raise RecordingError(
                f"capture {str(path)!r} is of robot pair {demo.robot!r}, the first of "
                f"{first.robot!r}; a dataset holds one robot pair"
            )
    return write_export(out, captures, demos, lambda tmp: _write_pair(tmp, captures, demos))


def _write_pair(tmp: Path, captures: Sequence[str | Path], demos: Sequence[DemoArrays]) -> None:
    import h5py

    from handbridge.hand import JOINT_NAMES

    first = demos[0]
    with h5py.File(tmp, "w") as h5:
        data = h5.create_group("data")
        write_demo_groups(data, captures, demos, {"robot": first.robot, "side": "both", "hands": 2})
        _robot_groups(h5, first, first.robot.split("+"))
        h5.create_group("hand").create_dataset(
            "joint_names", data=np.array(JOINT_NAMES, dtype=h5py.string_dtype())
        )


__all__ = ["demo_from_pair_capture", "export_pair_hdf5"]
