"""The retargeter interface and what every retargeter shares.

A retargeter turns the 21 human hand keypoints of one frame, (21, 3) [m] in the human hand
frame (``handbridge.hand`` conventions: wrist at the origin, +z toward the middle MCP, +y
toward the index side, +x the palm normal of a right hand), into a `RobotCommand`.
`Retargeter.retarget` does the shared part: input validation (NaN or missing keypoints:
hold the last valid command, flagged), scaling into the robot palm frame
(`HandScaling`), the optional jitter filter, the method-specific solve, the safety layer
(joint limits, penetration <= tolerance, by MuJoCo's own collision detection), fingertip
errors and timing. `build_retargeter` picks the method.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandModelError, RetargetConfigError, choices
from handbridge.hand.joints import BASE_INDICES, FINGERS
from handbridge.retarget.command import RobotCommand
from handbridge.retarget.config import Method, RetargetConfig
from handbridge.retarget.filters import make_filter
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.safety import SafetyGuard, guarded_geom_pairs


class Retargeter(abc.ABC):
    """Human keypoints -> robot joint targets, one frame at a time (stateful: warm start,
    filter, last valid command).

    Attributes:
        config: The robot's retarget config.
        robot: The full robot model (every joint, with the fingertip sites).
        joint_names: Joint order of every `RobotCommand.q`.
        method: Which retargeter this is.
    """

    method: Method

    def __init__(self, config: RetargetConfig, robot: RobotHand | None = None) -> None:
        self.config = config
        self.robot = robot if robot is not None else config.build_robot()
        if robot is not None:
            config.validate(robot)
        self.joint_names = self.robot.joint_names
        self._site_ids = np.array([self.robot.site_id(s) for s in config.tip_sites], int)
        palm = config.palm_body or self.robot.model.body(1).name
        self._palm_id = self.robot.body_id(palm)
        self._tip_kp = config.tip_keypoints
        self._base_kp = np.array([BASE_INDICES[FINGERS.index(f)] for f in config.fingers], int)
        self._finger_factors = config.scaling.finger_factors(config.fingers)[:, None]
        self._hand_scale = config.scaling.scale
        self._rot_t = config.scaling.matrix.T.copy()
        self._shift = np.array(config.scaling.translation) + config.scaling.finger_shifts(
            config.fingers
        )  # (k, 3): the translation and each finger's offset
        pairs = guarded_geom_pairs(self.robot, config.collision.pairs)
        if config.collision.all_pairs:
            pairs = np.unique(np.vstack([pairs, self.robot.collision_pairs()]), axis=0)
        self.guard = SafetyGuard(self.robot, config.safety, pairs)
        self._filter = make_filter(config.filter)
        self._frozen_idx = self.robot.joint_indices([n for n, _ in config.freeze])
        self._frozen_val = np.array([v for _, v in config.freeze], dtype=float)
        self.neutral = self.robot.neutral()
        self.neutral[self._frozen_idx] = self._frozen_val
        self.neutral = self.guard.enforce(self.neutral, self.guard.neutral).q
        self.reset()

    def reset(self) -> None:
        """Forget the warm start, filter state and last command (start from neutral); no
        palm shift."""
        self.palm_shift = np.zeros(3)
        """(3,) [m] how far the robot palm is moved, in its own frame, from where the
        scaling puts it (a floating base's reach offset, `handbridge.sim.grasp`): the
        fingertip targets are taken relative to the moved palm, so that they stay where
        the human's are."""
        self.reach_errors = np.zeros((len(self.config.tip_sites), 3))
        """(k, 3) [m] the last command's fingertip targets minus its fingertips, in the
        palm frame (config finger order): where each tip falls short."""
        self._last_safe = self.neutral.copy()
        self._last_valid: RobotCommand | None = None
        self._filter.reset()
        self._frame = 0
        self._reset_solver()

    def _reset_solver(self) -> None:  # noqa: B027 (optional hook)
        """Method-specific reset (warm start)."""

    @abc.abstractmethod
    def _solve(
        self, targets: np.ndarray, keypoints: np.ndarray
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        """Method-specific solve: (k, 3) [m] palm-frame tip targets and the (21, 3) hand-
        frame keypoints -> (n,) [rad] joint targets (not yet guaranteed) and flags."""

    def _after_safety(self, q: np.ndarray) -> None:  # noqa: B027 (optional hook)
        """Tell the method the command that was actually sent (the warm start)."""

    def accept(self, q: ArrayLike) -> None:
        """A later safety stage (the pair guard of two hands) sent ``q`` (n,) [rad]
        instead of this retargeter's last output: it becomes the last safe command (the
        back-off target) and the warm start. ``q`` must be within the limits and free of
        self-penetration (that stage checks it)."""
        qa = np.array(q, dtype=float).reshape(-1)
        if qa.shape != self._last_safe.shape:
            raise HandModelError(f"q must have shape {self._last_safe.shape}, got {qa.shape}")
        self._last_safe = qa
        self._after_safety(qa)

    @property
    def error_labels(self) -> tuple[str, ...]:
        """What each entry of `RobotCommand.tip_errors` measures (the fingers, in order)."""
        return self.config.fingers

    def _tip_errors(self, q: np.ndarray, targets: np.ndarray) -> np.ndarray:
        tips = self.guard.site_positions(q, self._site_ids, self._palm_id)
        return np.linalg.norm(tips - targets, axis=1)

    def targets(self, keypoints: ArrayLike) -> np.ndarray:
        """(k, 3) [m] the scaled fingertip targets in the robot palm frame, in config
        finger order, from (21, 3) [m] hand-frame keypoints (no filtering)."""
        kp = np.asarray(keypoints, dtype=float)
        tips, bases = kp[self._tip_kp], kp[self._base_kp]
        p = bases + self._finger_factors * (tips - bases)  # == HandScaling.fingertip_targets
        return np.asarray(self._hand_scale * p @ self._rot_t + self._shift)

    def retarget(
        self, keypoints: ArrayLike | None, t: float | None = None, index: int | None = None
    ) -> RobotCommand:
        """Retarget one frame.

        Args:
            keypoints: (21, 3) [m] human keypoints in the hand frame; None, or any NaN/inf,
                means missing: the last valid command is held (``held`` flag).
            t: [s] timestamp for the filter; defaults to frame count / ``ik.rate``.
            index: Frame index for the command; defaults to a running count.

        Raises:
            HandModelError: ``keypoints`` is not (21, 3).
        """
        start = time.perf_counter()
        idx = self._frame if index is None else int(index)
        tt = self._frame / self.config.ik.rate if t is None else float(t)
        self._frame += 1
        kp = None if keypoints is None else np.asarray(keypoints, dtype=float)
        if kp is not None and kp.shape != (21, 3):
            raise HandModelError(f"keypoints must have shape (21, 3) [m], got {kp.shape}")
        if kp is None or not np.all(np.isfinite(kp)):
            return self._held(idx, start)
        targets = self._filter(self.targets(kp), tt) - self.palm_shift
        q_raw, flags = self._solve(targets, kp)
        safe = self.guard.enforce(q_raw, self._last_safe)
        q = safe.q
        self._last_safe = q.copy()
        self._after_safety(q)
        tip_err = self._tip_errors(q, targets)
        if targets.shape == self.reach_errors.shape:
            tips = self.guard.site_positions(q, self._site_ids, self._palm_id)
            self.reach_errors = targets - tips
        all_flags = list(flags)
        if safe.clipped:
            all_flags.append("clipped")
        if safe.backoff:
            all_flags.append("backoff")
        success = bool(np.all(tip_err <= self.config.ik.success_tolerance))
        if not success:
            all_flags.append("unreachable")
        cmd = RobotCommand(
            robot=self.config.name,
            joint_names=self.joint_names,
            q=q,
            tip_errors=tip_err,
            min_distance=self.guard.min_distance(q),
            success=success,
            held=False,
            time=time.perf_counter() - start,
            index=idx,
            penetration=safe.penetration,
            flags=tuple(dict.fromkeys(all_flags)),
        )
        self._last_valid = cmd
        return cmd

    def _held(self, idx: int, start: float) -> RobotCommand:
        last = self._last_valid
        q = last.q if last is not None else self._last_safe
        k = len(self.error_labels)
        return RobotCommand(
            robot=self.config.name,
            joint_names=self.joint_names,
            q=q,
            tip_errors=last.tip_errors if last is not None else np.full(k, np.nan),
            min_distance=last.min_distance if last is not None else self.guard.min_distance(q),
            success=False,
            held=True,
            time=time.perf_counter() - start,
            index=idx,
            penetration=last.penetration if last is not None else self.guard.penetration(q),
            flags=("held",),
        )

    def retarget_sequence(
        self, keypoints: ArrayLike, times: Sequence[float] | None = None
    ) -> list[RobotCommand]:
        """Retarget (N, 21, 3) [m] frames in order (warm-started); NaN frames are held."""
        kps = np.asarray(keypoints, dtype=float)
        if kps.ndim != 3 or kps.shape[1:] != (21, 3):
            raise HandModelError(f"keypoints must have shape (N, 21, 3) [m], got {kps.shape}")
        return [
            self.retarget(kps[i], None if times is None else times[i], i) for i in range(len(kps))
        ]


MethodArg = Method | None


def build_retargeter(
    config: RetargetConfig, method: MethodArg = None, robot: RobotHand | None = None
) -> Retargeter:
    """The retargeter ``method`` (default: the config's ``default_method``) for ``config``.

    Raises:
        RetargetConfigError: Unknown method (lists the valid ones), or a method the robot
            cannot use (``gripper`` on a hand, ``fingertip`` on a gripper).
    """
    from handbridge.retarget.gripper import GripperRetargeter
    from handbridge.retarget.joint_map import JointMapRetargeter
    from handbridge.retarget.pinch import PinchFingertipRetargeter

    table: dict[str, type[Retargeter]] = {
        "fingertip": PinchFingertipRetargeter,
        "joint_map": JointMapRetargeter,
        "gripper": GripperRetargeter,
    }
    name = method or config.default_method
    if name not in table:
        raise RetargetConfigError(f"unknown retarget method {name!r}; valid: {choices(table)}")
    if (config.kind == "gripper") != (name == "gripper"):
        valid = ["gripper"] if config.kind == "gripper" else ["fingertip", "joint_map"]
        raise RetargetConfigError(
            f"method {name!r} does not apply to {config.kind} {config.name!r}; valid: "
            f"{choices(valid)}"
        )
    if name == "joint_map" and not config.joint_map:
        raise RetargetConfigError(f"config {config.name!r} has no joint_map for method 'joint_map'")
    return table[name](config, robot)


__all__ = ["Retargeter", "build_retargeter"]
