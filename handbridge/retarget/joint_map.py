"""Joint-space retargeting: human joint angles from keypoints, mapped joint by joint.

`human_joint_angles` measures the 20 human joint angles (`JOINT_NAMES` order) directly
from the 21 keypoints in the hand frame, geometrically: for a finger, the MCP abduction is
the in-palm-plane angle of the proximal bone from the metacarpal direction (wrist -> MCP),
positive toward +y (the thumb side of a right hand); MCP flexion its angle out of the palm
plane toward the palm (+x); PIP and DIP the signed angles between consecutive bones about
the finger's lateral axis (flexion positive). For the thumb, CMC abduction and flexion are
the in-plane and out-of-plane angles of the metacarpal (CMC -> MCP) from +z, and MCP / IP
the angles between consecutive bones. A left hand is mirrored first (x -> -x), so the same
signs hold. Angles [rad].

`JointMapRetargeter` sets ``q[robot] = scale * angle[human] + offset`` for each entry of
the config's ``joint_map``, the rest at neutral; the safety layer clips and checks it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandModelError
from handbridge.hand.joints import JOINT_NAMES, Side
from handbridge.retarget.config import RetargetConfig
from handbridge.retarget.retargeter import Retargeter
from handbridge.retarget.robot import RobotHand

_FINGER_POINTS = np.array([[5, 6, 7, 8], [9, 10, 11, 12], [13, 14, 15, 16], [17, 18, 19, 20]])


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _signed(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle from vectors a to b (..., 3), signed by the rotation's component on axis."""
    cross = np.cross(a, b)
    return np.arctan2(np.einsum("...i,...i", cross, axis), np.einsum("...i,...i", a, b))


def human_joint_angles(keypoints: ArrayLike, side: Side = "right") -> np.ndarray:
    """(20,) [rad] human joint angles in `JOINT_NAMES` order from (21, 3) [m] hand-frame
    keypoints (or (N, 20) from (N, 21, 3)); see the module docstring for the definitions."""
    kp = np.asarray(keypoints, dtype=float)
    if kp.shape[-2:] != (21, 3):
        raise HandModelError(f"keypoints must have shape (..., 21, 3), got {kp.shape}")
    if side == "left":
        kp = kp * np.array([-1.0, 1.0, 1.0])
    batch = kp.reshape(-1, 21, 3)
    n = batch.shape[0]
    ex = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3))
    out = np.zeros((n, 20))
    wrist = batch[:, 0]
    pts = batch[:, _FINGER_POINTS]  # (n, 4 fingers, 4 points, 3)
    ref = _unit(pts[:, :, 0] - wrist[:, None])  # metacarpal direction
    ref_p = _unit(ref - ref[..., :1] * np.array([1.0, 0.0, 0.0]))  # in the palm plane
    lat = np.cross(ref_p, ex[:, None])  # lateral (flexion) axis, +y for a +z finger
    b1 = pts[:, :, 1] - pts[:, :, 0]
    b2 = pts[:, :, 2] - pts[:, :, 1]
    b3 = pts[:, :, 3] - pts[:, :, 2]
    abd = np.arctan2(np.einsum("nfi,nfi->nf", b1, lat), np.einsum("nfi,nfi->nf", b1, ref_p))
    inplane = np.hypot(np.einsum("nfi,nfi->nf", b1, lat), np.einsum("nfi,nfi->nf", b1, ref_p))
    flex = np.arctan2(b1[..., 0], inplane)
    pip = _signed(b1, b2, lat)
    dip = _signed(b2, b3, lat)
    fingers = np.stack([abd, flex, pip, dip], axis=-1)  # (n, 4, 4)
    out[:, 4:] = fingers.reshape(n, 16)
    t0 = batch[:, 2] - batch[:, 1]
    t1 = batch[:, 3] - batch[:, 2]
    t2 = batch[:, 4] - batch[:, 3]
    out[:, 0] = np.arctan2(t0[:, 1], t0[:, 2])
    out[:, 1] = np.arctan2(t0[:, 0], np.hypot(t0[:, 1], t0[:, 2]))
    cos1 = np.einsum("ni,ni->n", _unit(t0), _unit(t1))
    cos2 = np.einsum("ni,ni->n", _unit(t1), _unit(t2))
    out[:, 2] = np.arccos(np.clip(cos1, -1.0, 1.0))
    out[:, 3] = np.arccos(np.clip(cos2, -1.0, 1.0))
    return out.reshape((*kp.shape[:-2], 20))


class JointMapRetargeter(Retargeter):
    """Joint-space map: ``q[robot] = scale * angle[human] + offset`` (then clamped)."""

    method = "joint_map"

    def __init__(self, config: RetargetConfig, robot: RobotHand | None = None) -> None:
        super().__init__(config, robot)
        entries = config.joint_map
        self._human = np.array([JOINT_NAMES.index(e.human) for e in entries], int)
        self._robot = self.robot.joint_indices([e.robot for e in entries])
        self._scale = np.array([e.scale for e in entries])
        self._offset = np.array([e.offset for e in entries])

    def _solve(
        self, targets: np.ndarray, keypoints: np.ndarray
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        angles = human_joint_angles(keypoints, self.config.robot.side)
        q = self.neutral.copy()
        q[self._robot] = self._scale * angles[self._human] + self._offset
        lo, hi = self.robot.limits[:, 0], self.robot.limits[:, 1]
        return np.clip(q, lo, hi), ()


__all__ = ["JointMapRetargeter", "human_joint_angles"]
