"""`RobotCommand`: what a retargeter produces for one frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError, index_of
from handbridge.serial import array_from_record, array_to_record

CommandFlag = Literal["held", "unreachable", "clipped", "backoff", "restarted", "stalled", "grasp"]
FLAGS: tuple[CommandFlag, ...] = get_args(CommandFlag)
"""Flags a command may carry (`CommandFlag`): ``held`` (input invalid: last valid command held),
``unreachable`` (a tip is further than the success tolerance: best effort), ``clipped``
(the solver's output left the joint limits and was clipped), ``backoff`` (the output
penetrated deeper than the tolerance and was moved back toward the last safe command),
``restarted`` (the IK stalled and was restarted from the neutral pose), ``stalled`` (it
stalled and the restart did not help), ``grasp`` (the grasp controller of the simulation,
`handbridge.sim.grasp`, closed or squeezed a finger on the object)."""


_RECORD_KEYS = frozenset(
    {"robot", "joint_names", "q", "tip_errors", "min_distance", "success", "held", "time",
     "index", "penetration"}
)  # fmt: skip


def _float_array(record: Any, key: str) -> np.ndarray:
    """A float array record (``RecordingError`` -> `RetargetConfigError`)."""
    from handbridge.errors import RecordingError

    try:
        array = array_from_record(record)
    except RecordingError as exc:
        raise RetargetConfigError(f"RobotCommand record: {key}: {exc}") from None
    if array.dtype.kind != "f":
        raise RetargetConfigError(f"RobotCommand record: {key} has dtype {array.dtype}, want float")
    return array


@dataclass(frozen=True)
class RobotCommand:
    """Joint targets for one frame, with how well and how safely they were found.

    Attributes:
        robot: Config name of the robot (``allegro_right``).
        joint_names: Robot joint names, the order of ``q``.
        q: (n,) [rad] joint targets (inside the joint limits, always).
        tip_errors: (k,) [m] distance of each robot fingertip to its scaled human target
            (the gripper: opening error), in the config's finger order.
        min_distance: [m] smallest distance between guarded geom pairs (negative:
            penetration depth); ``inf`` when no pair is within the checked range.
        success: Every tip within the success tolerance, and the input valid.
        held: The input was invalid (NaN / missing keypoints): this is the last valid
            command, held.
        time: [s] wall time the retargeter spent on this frame.
        index: Frame index (-1 when unknown).
        penetration: [m] deepest penetration between any robot geoms that may collide
            (0 when none), as MuJoCo's collision detection measures it.
        flags: Names from `FLAGS` that apply to this frame.
        base_pose: (7,) where the robot's root (its model frame) should be: position [m]
            + quaternion (w, x, y, z) in the simulation's world (the mapped human wrist,
            after the wrist safety); (0,) when the base is not commanded (a fixed hand).
    """

    robot: str
    joint_names: tuple[str, ...]
    q: np.ndarray
    tip_errors: np.ndarray
    min_distance: float
    success: bool
    held: bool = False
    time: float = 0.0
    index: int = -1
    penetration: float = 0.0
    flags: tuple[str, ...] = field(default=())
    base_pose: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float).reshape(-1)
        if q.shape[0] != len(self.joint_names):
            raise RetargetConfigError(
                f"RobotCommand: q has {q.shape[0]} values for {len(self.joint_names)} joints"
            )
        unknown = [f for f in self.flags if f not in FLAGS]
        if unknown:
            raise RetargetConfigError(f"RobotCommand: unknown flag {unknown[0]!r}; valid: {FLAGS}")
        q.setflags(write=False)
        base = np.array(self.base_pose, dtype=float).reshape(-1)
        if base.shape not in ((0,), (7,)) or not np.all(np.isfinite(base)):
            raise RetargetConfigError(
                f"RobotCommand: base_pose must be (7,) finite position + quaternion or (0,); "
                f"got shape {base.shape}"
            )
        if base.size and abs(float(np.linalg.norm(base[3:])) - 1.0) > 1e-6:
            raise RetargetConfigError("RobotCommand: base_pose quaternion is not unit length")
        base.setflags(write=False)
        object.__setattr__(self, "base_pose", base)
        tips = np.asarray(self.tip_errors, dtype=float).reshape(-1)
        tips.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "tip_errors", tips)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "flags", tuple(self.flags))

    def as_dict(self) -> dict[str, float]:
        """Joint targets by name [rad]."""
        return dict(zip(self.joint_names, self.q.tolist(), strict=True))

    def position(self, joint: str) -> float:
        """Target of one joint [rad] (raises listing the joints)."""
        index = index_of(joint, self.joint_names, RetargetConfigError, "joint", "this command")
        return float(self.q[index])

    def replays(self, other: RobotCommand) -> bool:
        """Whether ``other`` is this command bit for bit where a replay must match it: the
        joint targets (dtype and bytes), the joint names, the hold flag and the frame index."""
        return (
            self.q.dtype == other.q.dtype
            and self.q.tobytes() == other.q.tobytes()
            and bool(self.held) == bool(other.held)
            and int(self.index) == int(other.index)
            and tuple(self.joint_names) == tuple(other.joint_names)
        )

    def to_record(self) -> dict[str, Any]:
        """A JSON-able record; `from_record` restores it bit-exactly."""
        return {
            "type": "RobotCommand",
            "robot": self.robot,
            "joint_names": list(self.joint_names),
            "q": array_to_record(self.q),
            "tip_errors": array_to_record(self.tip_errors),
            "min_distance": array_to_record(np.array([self.min_distance], dtype=np.float64)),
            "success": bool(self.success),
            "held": bool(self.held),
            "time": array_to_record(np.array([self.time], dtype=np.float64)),
            "index": int(self.index),
            "penetration": array_to_record(np.array([self.penetration], dtype=np.float64)),
            "flags": list(self.flags),
            "base_pose": array_to_record(self.base_pose),
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> RobotCommand:
        """Inverse of `to_record`; checks every field's type (records may come from a peer).

        Raises:
            RetargetConfigError: a missing key, a field of the wrong type or shape.
        """
        if not isinstance(record, dict):
            raise RetargetConfigError(f"not a RobotCommand record: {type(record).__name__}")
        missing = sorted(_RECORD_KEYS - set(record))
        if missing:
            raise RetargetConfigError(f"RobotCommand record lacks {missing}")
        names, flags = record["joint_names"], record.get("flags", [])
        if not isinstance(record["robot"], str):
            raise RetargetConfigError("RobotCommand record: robot must be a string")
        for key, items in (("joint_names", names), ("flags", flags)):
            if not isinstance(items, list) or not all(isinstance(n, str) for n in items):
                raise RetargetConfigError(f"RobotCommand record: {key} must be a list of strings")
        if len(set(names)) != len(names):
            raise RetargetConfigError("RobotCommand record: joint_names repeat a name")
        for key in ("success", "held"):
            if not isinstance(record[key], bool):
                raise RetargetConfigError(f"RobotCommand record: {key} must be true or false")
        index = record["index"]
        if not isinstance(index, int) or isinstance(index, bool) or not -1 <= index < 2**53:
            raise RetargetConfigError(
                f"RobotCommand record: index {index!r:.24} is not a frame index"
            )
        q = _float_array(record["q"], "q")
        if q.shape != (len(names),):
            raise RetargetConfigError(
                f"RobotCommand record: q has shape {q.shape} for {len(names)} joint names"
            )
        scalars = {k: _float_array(record[k], k) for k in ("min_distance", "time", "penetration")}
        for key, value in scalars.items():
            if value.shape != (1,):
                raise RetargetConfigError(f"RobotCommand record: {key} must hold one value")
        return cls(
            robot=record["robot"],
            joint_names=tuple(names),
            q=q,
            tip_errors=_float_array(record["tip_errors"], "tip_errors").reshape(-1),
            min_distance=float(scalars["min_distance"][0]),
            success=record["success"],
            held=record["held"],
            time=float(scalars["time"][0]),
            index=index,
            penetration=float(scalars["penetration"][0]),
            flags=tuple(flags),
            base_pose=(
                _float_array(record["base_pose"], "base_pose")
                if "base_pose" in record
                else np.zeros(0)
            ),
        )

    @staticmethod
    def check_q(q: ArrayLike, n: int) -> np.ndarray:
        """(n,) float array from ``q`` or a `RetargetConfigError` naming the shape."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (n,):
            raise RetargetConfigError(f"expected q of shape ({n},), got {arr.shape}")
        return arr


__all__ = ["FLAGS", "CommandFlag", "RobotCommand"]
