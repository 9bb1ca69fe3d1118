"""The ``poses.npz`` arrays: tracked observations and their IK poses, stacked per frame.

`handbridge track` and ``handbridge batch track`` write them; ``handbridge retarget
--poses`` reads ``joint_angles`` back. Key names follow the ground truth's where they
overlap (see the README).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def observations_to_arrays(
    observations: list[Any], poses: list[Any], model: Any
) -> dict[str, np.ndarray]:
    """Stack observations (and their IK poses) into the ``poses.npz`` arrays."""
    from handbridge.hand import JOINT_NAMES, KEYPOINT_NAMES

    t = len(observations)
    out: dict[str, np.ndarray] = {
        "frame_index": np.array([o.index for o in observations], np.int64),
        "timestamps": np.array([o.timestamp for o in observations]),
        "track_id": np.array([o.track_id for o in observations], np.int64),
        "has_hand": np.array([o.has_hand for o in observations], bool),
        "tips_left": np.stack([o.tips for o in observations]) if t else np.zeros((0, 5, 3)),
        "tips_seen": np.stack([o.tips_seen for o in observations]) if t else np.zeros((0, 5), bool),
        "tips_confidence": np.stack([o.tips_confidence for o in observations])
        if t
        else np.zeros((0, 5)),
        "wrist_pose_left": np.stack([o.palm_pose for o in observations])
        if t
        else np.zeros((0, 4, 4)),
        "palm_reliable": np.array(
            [o.has_hand and "palm_unreliable" not in o.flags for o in observations], bool
        ),
        "palm_confidence": np.array([o.palm_confidence for o in observations]),
        "joint_angles": np.full((t, len(JOINT_NAMES)), np.nan),
        "joint_names": np.array(JOINT_NAMES),
        "keypoint_names": np.array(KEYPOINT_NAMES),
        "keypoints_left": np.full((t, 21, 3), np.nan),
        "ik_residuals": np.full((t, 5), np.nan),
        "time_perception": np.array([o.timings.get("total", np.nan) for o in observations]),
        "tips_source": np.array([o.tips_source for o in observations], dtype="U9").reshape(t, 5),
    }
    for i, p in enumerate(poses):
        if p is None:
            continue
        out["joint_angles"][i] = p.angles
        out["keypoints_left"][i] = model.forward(p)
        out["ik_residuals"][i] = p.residuals
    return out
