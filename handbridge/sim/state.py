"""`SimState`: what the simulated robot hand is doing after one frame, by joint name."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handbridge.errors import RecordingError, SimulationError
from handbridge.readonly import frozen_array
from handbridge.serial import array_from_record, array_to_record, reading_record

_ARRAYS = (
    "qpos",
    "qvel",
    "targets",
    "object_pose",
    "contact_positions",
    "contact_normals",
    "contact_forces",
    "contact_distances",
)
_OPTIONAL = ("base_pose", "base_target")
"""Arrays a record may lack (captures made before the floating base)."""
_SCALARS = ("time", "grasp_epsilon", "grasp_volume")
_KEYS = frozenset(
    (*_ARRAYS, *_SCALARS, "index", "robot", "joint_names", "contact_bodies", "force_closure")
)
_ALL_KEYS = _KEYS | frozenset(_OPTIONAL)


def _frozen(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    return frozen_array(a, shape, f"SimState.{name}", SimulationError)


@dataclass(frozen=True, eq=False)
class SimState:
    """The simulated hand after one frame (immutable).

    Attributes:
        time: simulation time [s].
        index: frame index (the command's index when it had one, else a running count).
        robot: the robot's name.
        joint_names: robot joint names, the order of `qpos`, `qvel` and `targets`.
        qpos: (n,) joint positions [rad].
        qvel: (n,) joint velocities [rad/s].
        targets: (n,) joint targets in force [rad] (NaN for a joint never commanded).
        object_pose: (7,) the object's position [m] and quaternion (w, x, y, z) in the
            world frame; (0,) when the scene has no object.
        contact_positions: (k, 3) robot-object contact points, world frame [m].
        contact_normals: (k, 3) unit contact normals pointing into the object.
        contact_forces: (k, 3) force of the robot on the object at each contact [N], world.
        contact_distances: (k,) signed contact distances [m] (negative = penetration).
        contact_bodies: (k,) the robot body of each contact.
        grasp_epsilon: GraspIt epsilon quality (Ferrari-Canny L1) of the contacts; 0
            without force closure, NaN when quality was not computed.
        grasp_volume: GraspIt volume quality of the grasp wrench space; 0 without force
            closure, NaN when quality or the volume (`SimConfig.volume`) was not computed.
        force_closure: whether the contacts are in force closure.
        base_pose: (7,) the robot root's pose, position [m] + quaternion (w, x, y, z) in
            the world, for a floating base; (0,) for a fixed one.
        base_target: (7,) where the floating base's weld pulls the root; (0,) if fixed.
    """

    time: float
    index: int
    robot: str
    joint_names: tuple[str, ...]
    qpos: np.ndarray
    qvel: np.ndarray
    targets: np.ndarray
    object_pose: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    contact_normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    contact_forces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    contact_distances: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_bodies: tuple[str, ...] = ()
    grasp_epsilon: float = 0.0
    grasp_volume: float = 0.0
    force_closure: bool = False
    base_pose: np.ndarray = field(default_factory=lambda: np.zeros(0))
    base_target: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.joint_names)
        n = len(names)
        k = len(self.contact_bodies)
        put = object.__setattr__
        put(self, "joint_names", names)
        put(self, "contact_bodies", tuple(str(b) for b in self.contact_bodies))
        put(self, "time", float(self.time))
        put(self, "index", int(self.index))
        put(self, "robot", str(self.robot))
        put(self, "grasp_epsilon", float(self.grasp_epsilon))
        put(self, "grasp_volume", float(self.grasp_volume))
        put(self, "force_closure", bool(self.force_closure))
        for name in ("qpos", "qvel", "targets"):
            put(self, name, _frozen(getattr(self, name), (n,), name))
        pose = np.asarray(self.object_pose)
        put(self, "object_pose", _frozen(pose, (7,) if pose.size else (0,), "object_pose"))
        for name in _OPTIONAL:
            value = np.asarray(getattr(self, name))
            put(self, name, _frozen(value, (7,) if value.size else (0,), name))
        for name in ("contact_positions", "contact_normals", "contact_forces"):
            put(self, name, _frozen(getattr(self, name), (k, 3), name))
        put(self, "contact_distances", _frozen(self.contact_distances, (k,), "contact_distances"))

    @property
    def num_contacts(self) -> int:
        """Number of robot-object contacts."""
        return len(self.contact_bodies)

    def joint(self, name: str) -> float:
        """The position [rad] of one joint by name."""
        try:
            return float(self.qpos[self.joint_names.index(name)])
        except ValueError:
            raise SimulationError(
                f"no joint {name!r} in the {self.robot} state; valid: {', '.join(self.joint_names)}"
            ) from None

    def as_dict(self) -> dict[str, float]:
        """Joint positions [rad] by name."""
        return dict(zip(self.joint_names, self.qpos.tolist(), strict=True))

    def to_record(self) -> dict[str, Any]:
        """A JSON-able dict that `from_record` turns back bit-exactly."""
        rec: dict[str, Any] = {
            name: array_to_record(getattr(self, name)) for name in (*_ARRAYS, *_OPTIONAL)
        }
        rec.update({name: getattr(self, name) for name in _SCALARS})
        rec.update(
            index=self.index,
            robot=self.robot,
            joint_names=list(self.joint_names),
            contact_bodies=list(self.contact_bodies),
            force_closure=self.force_closure,
        )
        return rec

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> SimState:
        """The state stored by `to_record`.

        Raises:
            RecordingError: when the record lacks or adds keys or holds bad values.
        """
        if not isinstance(record, dict) or not (_KEYS <= set(record) <= _ALL_KEYS):
            got = sorted(record) if isinstance(record, dict) else type(record).__name__
            raise RecordingError(
                f"not a SimState record: want keys {sorted(_KEYS)} (optional: "
                f"{list(_OPTIONAL)}), got {got}"
            )
        arrays = {
            name: array_from_record(record[name])
            for name in (*_ARRAYS, *_OPTIONAL)
            if name in record
        }
        with reading_record("SimState", (SimulationError, TypeError, ValueError)):
            return cls(
                time=float(record["time"]),
                grasp_epsilon=float(record["grasp_epsilon"]),
                grasp_volume=float(record["grasp_volume"]),
                index=int(record["index"]),
                robot=str(record["robot"]),
                joint_names=tuple(record["joint_names"]),
                contact_bodies=tuple(record["contact_bodies"]),
                force_closure=bool(record["force_closure"]),
                **arrays,
            )


__all__ = ["SimState"]
