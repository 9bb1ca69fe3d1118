"""Pinch retargeting onto a parallel gripper (the Robotiq 2F-85).

The human pinch aperture (thumb tip to index tip distance [m]) maps linearly onto the
gripper's opening: ``closed_aperture`` and below closes it, ``open_aperture`` and above
opens it fully. The 2F-85 is a closed linkage (joint equalities and connect constraints),
so its pose as a function of the control is tabulated once, by letting MuJoCo settle the
linkage at evenly spaced controls; a target opening is then interpolated in that table
(every joint) and the command's error is the opening the interpolated pose really has
(forward kinematics) minus the target. Units: m, rad.
"""

from __future__ import annotations

import mujoco
import numpy as np

from handbridge.errors import RetargetConfigError
from handbridge.retarget.config import RetargetConfig
from handbridge.retarget.retargeter import Retargeter
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.settings import GripperSettings

SETTLE_STEPS = 400
"""Physics steps per table entry (0.8 s at the model's 2 ms step: the linkage settles)."""


class GripperTable:
    """Settled gripper poses over the control range: ``gap (m,)`` [m] and ``q (m, n)``."""

    def __init__(self, robot: RobotHand, settings: GripperSettings) -> None:
        m = robot.model
        if m.nu != 1:
            raise RetargetConfigError(
                f"{robot.source}: a gripper needs exactly one actuator, it has {m.nu}"
            )
        lo, hi = m.actuator_ctrlrange[0] if m.actuator_ctrllimited[0] else (0.0, 1.0)
        data = mujoco.MjData(m)
        self._left = robot.body_id(settings.left_pad)
        self._right = robot.body_id(settings.right_pad)
        gaps, qs = [], []
        for c in np.linspace(lo, hi, settings.table_points):
            data.ctrl[0] = c
            for _ in range(SETTLE_STEPS):
                mujoco.mj_step(m, data)
            mujoco.mj_kinematics(m, data)
            gaps.append(self._gap(data))
            qs.append(np.clip(data.qpos[robot.qpos_adr], robot.limits[:, 0], robot.limits[:, 1]))
        gap = np.array(gaps)
        order = np.argsort(gap)
        self.gap = gap[order]
        self.q = np.array(qs)[order]
        self.robot = robot

    def _gap(self, data: mujoco.MjData) -> float:
        return float(np.linalg.norm(data.xpos[self._left] - data.xpos[self._right]))

    def q_for_gap(self, gap: float) -> np.ndarray:
        """(n,) [rad] the tabulated pose (interpolated) with opening ``gap`` [m]."""
        g = float(np.clip(gap, self.gap[0], self.gap[-1]))
        return np.array([np.interp(g, self.gap, self.q[:, j]) for j in range(self.q.shape[1])])

    def gap_of(self, q: np.ndarray, data: mujoco.MjData) -> float:
        """[m] opening of pose ``q`` by forward kinematics."""
        self.robot.qpos_from_q(q, data.qpos)
        mujoco.mj_kinematics(self.robot.model, data)
        return self._gap(data)


class GripperRetargeter(Retargeter):
    """Pinch aperture -> gripper opening (see the module docstring)."""

    method = "gripper"

    def __init__(self, config: RetargetConfig, robot: RobotHand | None = None) -> None:
        if config.kind != "gripper" or config.gripper is None:
            raise RetargetConfigError(f"config {config.name!r} is not a gripper config")
        super().__init__(config, robot)
        self.settings = config.gripper
        self.table = GripperTable(self.robot, self.settings)
        self._data = mujoco.MjData(self.robot.model)
        self._target_gap = float(self.table.gap[-1])
        fingers = config.fingers
        if "thumb" not in fingers or "index" not in fingers:
            raise RetargetConfigError(
                f"gripper config {config.name!r} needs fingertips 'thumb' and 'index'"
            )

    @property
    def opening_range(self) -> tuple[float, float]:
        """[m] smallest and largest opening (pad to pad) of the gripper."""
        return float(self.table.gap[0]), float(self.table.gap[-1])

    def target_gap(self, keypoints: np.ndarray) -> float:
        """[m] the opening a (21, 3) keypoint frame asks for."""
        s = self.settings
        aperture = float(np.linalg.norm(keypoints[4] - keypoints[8]))
        frac = np.clip((aperture - s.closed_aperture) / (s.open_aperture - s.closed_aperture), 0, 1)
        lo, hi = self.opening_range
        return lo + float(frac) * (hi - lo)

    def _solve(
        self, targets: np.ndarray, keypoints: np.ndarray
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        self._target_gap = self.target_gap(keypoints)
        return self.table.q_for_gap(self._target_gap), ()

    @property
    def error_labels(self) -> tuple[str, ...]:
        """The gripper reports one error: the opening [m]."""
        return ("opening",)

    def _tip_errors(self, q: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return np.array([abs(self.table.gap_of(q, self._data) - self._target_gap)])


__all__ = ["GripperRetargeter", "GripperTable"]
