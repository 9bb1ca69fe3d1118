"""The floating robot base: the hand's root on a soft 6-DoF weld to a mocap target.

A fixed hand is attached to the world at its mount. A floating hand is attached to a body
with a free joint instead (``robot/handbridge_base``, its frame the robot's model frame),
and a ``weld`` equality ties that body to a mocap body (``handbridge_base_target``) that
the caller poses. The weld is soft (``solref``/``solimp``): it is one more constraint the
solver balances against the contacts, so a target below the table top presses the hand
onto the table with a bounded force instead of moving it through (no teleporting).

Within a frame the target moves from its previous pose to the new one in equal steps over
the physics substeps (position linearly, orientation by slerp), so the weld sees a
continuous motion and not a jump every 1/30 s.

Units: m, rad, s. Poses are (4, 4) ``root_to_world`` matrices or (7,) position +
quaternion (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import SimulationError, choices

BaseMode = Literal["auto", "fixed", "floating"]
BASE_MODES: tuple[str, ...] = ("auto", "fixed", "floating")
"""``fixed``: bolted to the mount; ``floating``: on the weld; ``auto``: floating in scenes
with a free object, fixed otherwise."""

BASE_BODY = "handbridge_base"
"""Name (after the robot prefix) of the floating body the robot is attached to."""

TARGET_BODY = "handbridge_base_target"
"""Name of the mocap body the base is welded to."""

BASE_JOINT = "handbridge_base_free"
"""Name (after the robot prefix) of the base's free joint."""


@dataclass(frozen=True)
class FloatingBaseConfig:
    """How soft the weld between the robot's root and its target is."""

    timeconst: float = 0.01
    """Weld time constant [s] (``solref[0]``): how fast a violation decays; at least two
    physics steps. Smaller follows the target more closely, and presses harder when a
    contact holds the hand back."""
    dampratio: float = 1.0
    """Weld damping ratio (``solref[1]``): 1 is critically damped."""
    impedance: tuple[float, float, float] = (0.9, 0.95, 0.001)
    """``solimp`` (dmin, dmax, width [m]) of the weld, MuJoCo's defaults."""
    torquescale: float = 1.0
    """Weld torque scale [m]: how rotation errors weigh against position errors."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timeconst) and self.timeconst > 0):
            raise SimulationError(f"base timeconst must be > 0 [s]; got {self.timeconst}")
        if not (math.isfinite(self.dampratio) and self.dampratio > 0):
            raise SimulationError(f"base dampratio must be > 0; got {self.dampratio}")
        lo, hi, width = (float(v) for v in self.impedance)
        if not (0 < lo <= hi < 1 and width > 0):
            raise SimulationError(
                f"base impedance must be (dmin, dmax, width) with 0 < dmin <= dmax < 1 and "
                f"width > 0; got {self.impedance}"
            )
        if not (math.isfinite(self.torquescale) and self.torquescale > 0):
            raise SimulationError(f"base torquescale must be > 0 [m]; got {self.torquescale}")


def check_base_mode(mode: str) -> BaseMode:
    """``mode`` if it is one of `BASE_MODES`, else a `SimulationError` listing them."""
    if mode not in BASE_MODES:
        raise SimulationError(f"unknown base mode {mode!r}; valid: {choices(BASE_MODES)}")
    return mode  # type: ignore[return-value]


def free_joints(model: mujoco.MjModel) -> tuple[str, ...]:
    """Names of the free joints of a model (a floating robot must have none)."""
    return tuple(
        model.joint(j).name or f"#{j}"
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    )


def scene_has_free_body(spec: mujoco.MjSpec) -> bool:
    """Whether a scene spec holds a free-moving body (an object to grasp)."""
    return any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in spec.joints)


def add_floating_base(
    spec: mujoco.MjSpec,
    pos: np.ndarray,
    quat: np.ndarray,
    prefix: str,
    config: FloatingBaseConfig,
    target: str = TARGET_BODY,
) -> mujoco.MjsFrame:
    """Add the base body (free joint), its mocap target and the weld to a scene spec.

    Args:
        spec: the scene (changed in place).
        pos, quat: (3,) [m], (4,) start pose of the robot's model frame in the world.
        prefix: the robot's name prefix (the base's names take it, so the simulation
            counts it as the robot's and never as an object).
        config: the weld's softness.
        target: the mocap body's name (one per floating robot).

    Returns:
        The frame in the base body to attach the robot spec to.
    """
    base = spec.worldbody.add_body(name=prefix + BASE_BODY, pos=pos, quat=quat)
    # A light body of its own: the hand's bodies carry the real mass.
    base.mass = 1e-3
    base.inertia = [1e-7, 1e-7, 1e-7]
    base.explicitinertial = True
    base.add_freejoint(name=prefix + BASE_JOINT)
    spec.worldbody.add_body(name=target, mocap=True, pos=pos, quat=quat)
    weld = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=prefix + BASE_BODY,
        name2=target,
    )
    weld.name = "handbridge_base_weld" if target == TARGET_BODY else f"{target}_weld"
    data = np.zeros(len(weld.data))
    data[6] = 1.0  # relative pose: identity (anchor 0, offset 0, quaternion 1 0 0 0)
    data[10] = config.torquescale
    weld.data = data
    weld.solref = [config.timeconst, config.dampratio]
    weld.solimp = [*config.impedance, 0.5, 2.0]
    return base.add_frame()


def pose7_from_matrix(pose: ArrayLike) -> np.ndarray:
    """(7,) position [m] + quaternion (w, x, y, z) of a (4, 4) pose."""
    m = np.asarray(pose, dtype=float)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(m[:3, :3]).reshape(9))
    return np.concatenate([m[:3, 3], quat])


def matrix_from_pose7(pose: ArrayLike) -> np.ndarray:
    """(4, 4) pose of a (7,) position [m] + quaternion (w, x, y, z)."""
    p = np.asarray(pose, dtype=float)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, p[3:] / np.linalg.norm(p[3:]))
    out = np.eye(4)
    out[:3, :3] = rot.reshape(3, 3)
    out[:3, 3] = p[:3]
    return out


ORTHO_TOLERANCE = 1e-6
"""|R R^T - I| allowed per entry of a root pose's rotation block (np.allclose's atol;
its rtol 1e-5 adds to the diagonal)."""

LAST_ROW_TOLERANCE = 1e-8
"""Allowed deviation of a root pose's last row from (0, 0, 0, 1) (np.allclose's
defaults, as ``ORTHO_TOLERANCE``)."""


def check_root_pose(pose: ArrayLike) -> np.ndarray:
    """A (4, 4) rigid ``root_to_world`` pose as a float array, or a `SimulationError`."""
    m = np.asarray(pose, dtype=float)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise SimulationError(f"base pose must be a finite (4, 4) matrix; got shape {m.shape}")
    # It runs every frame: on Python floats, since numpy's per-call cost on 3-vectors
    # (np.cross, np.allclose) was most of what a floating base added to a frame.
    (a, b, c, _), (d, e, f, _), (g, h, i, _), last = m.tolist()
    diag = 1e-5 + ORTHO_TOLERANCE
    det = (b * f - c * e) * g + (c * d - a * f) * h + (a * e - b * d) * i
    if (
        abs(a * a + b * b + c * c - 1.0) > diag
        or abs(d * d + e * e + f * f - 1.0) > diag
        or abs(g * g + h * h + i * i - 1.0) > diag
        or abs(a * d + b * e + c * f) > ORTHO_TOLERANCE
        or abs(a * g + b * h + c * i) > ORTHO_TOLERANCE
        or abs(d * g + e * h + f * i) > ORTHO_TOLERANCE
        or det < 0
        or max(abs(last[0]), abs(last[1]), abs(last[2])) > LAST_ROW_TOLERANCE
        or abs(last[3] - 1.0) > 1e-5 + LAST_ROW_TOLERANCE
    ):
        raise SimulationError("base pose is not a rigid transform (rotation block, last row)")
    return m


class PosePath:
    """Poses between ``start`` and ``end`` (7,): position linearly, orientation along the
    shortest rotation (slerp); the rotation is found once, each sample costs microseconds."""

    def __init__(self, start: np.ndarray, end: np.ndarray) -> None:
        self.start = np.asarray(start, dtype=float)
        stop = np.asarray(end, dtype=float)
        self._pos, qa = self.start[:3], self.start[3:]
        self.delta = stop[:3] - self._pos
        qb = stop[3:]
        if float(qa.dot(qb)) < 0:
            qb = -qb
        inv, rel = np.empty(4), np.empty(4)
        mujoco.mju_negQuat(inv, qa)
        mujoco.mju_mulQuat(rel, inv, qb)
        self.velocity = np.empty(3)  # [rad] rotation vector, in the start frame
        mujoco.mju_quat2Vel(self.velocity, rel, 1.0)

    def at(self, fraction: float, pos: np.ndarray, quat: np.ndarray) -> None:
        """Write the pose a ``fraction`` in [0, 1] of the way into ``pos`` (3,), ``quat``
        (4,) (e.g. a mocap body's rows)."""
        np.add(self._pos, fraction * self.delta, out=pos)
        quat[:] = self.start[3:]
        mujoco.mju_quatIntegrate(quat, self.velocity, fraction)

    def waypoints(self, fractions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, 3) positions and (k, 4) quaternions a ``fractions`` (k,) of the way (the
        poses of `at`, made at once)."""
        positions = self._pos + fractions[:, None] * self.delta
        quats = np.empty((len(fractions), 4))
        quats[:] = self.start[3:]
        for quat, fraction in zip(quats, fractions.tolist(), strict=True):
            mujoco.mju_quatIntegrate(quat, self.velocity, fraction)
        return positions, quats


def interpolate(start: np.ndarray, end: np.ndarray, fraction: float) -> np.ndarray:
    """(7,) pose a ``fraction`` in [0, 1] of the way from ``start`` to ``end`` (7,)."""
    pos, quat = np.empty(3), np.empty(4)
    PosePath(start, end).at(fraction, pos, quat)
    return np.concatenate([pos, quat])


def pose_error(actual: np.ndarray, wanted: np.ndarray) -> tuple[float, float]:
    """Position [m] and rotation [rad] distance between two (7,) poses."""
    dp = float(np.linalg.norm(actual[:3] - wanted[:3]))
    dot = abs(float(np.dot(actual[3:], wanted[3:])))
    dot /= float(np.linalg.norm(actual[3:]) * np.linalg.norm(wanted[3:]))
    return dp, 2.0 * math.acos(min(1.0, dot))


__all__ = [
    "BASE_BODY",
    "BASE_JOINT",
    "BASE_MODES",
    "TARGET_BODY",
    "BaseMode",
    "FloatingBaseConfig",
    "PosePath",
    "add_floating_base",
    "check_base_mode",
    "check_root_pose",
    "free_joints",
    "interpolate",
    "matrix_from_pose7",
    "pose7_from_matrix",
    "pose_error",
    "scene_has_free_body",
]
