"""How a robot's joint targets drive its actuators in a scene, and the actuators and
gravity compensation added to a robot's spec before it is attached.

`actuator_map` reads, for one attached robot, each actuator's length as a linear map of the
joint targets (joint gear, or a fixed tendon's coefficients: Shadow's ``*FJ0`` take J1 + J2).

Units: rad, m, N m/rad.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np

from handbridge.errors import SimulationError


def compensate_gravity(spec: mujoco.MjSpec, prefixes: str | tuple[str, ...]) -> None:
    """Full gravity compensation on every body of `spec` whose name starts with one of
    `prefixes` (the robots' bodies)."""
    for body in spec.bodies:
        if body.name.startswith(prefixes):
            body.gravcomp = 1.0


def add_fallback_actuators(spec: mujoco.MjSpec, robot: Any, kp: float) -> None:
    """Position actuators of gain ``kp`` [N m/rad] on ``robot`` 's undriven joints
    (`undriven_joints`), added to ``spec`` (the robot's copy, before it is attached)."""
    for joint in undriven_joints(robot.model, robot.joint_names):
        act = spec.add_actuator(name=f"handbridge_{joint}", target=joint)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=kp, dampratio=1.0, inheritrange=True)


def undriven_joints(model: mujoco.MjModel, joint_names: Sequence[str]) -> tuple[str, ...]:
    """The joints among ``joint_names`` that no actuator moves, directly or through a
    tendon, and that no joint equality slaves to another joint."""
    driven: set[int] = set()
    for a in range(model.nu):
        trn, target = int(model.actuator_trntype[a]), int(model.actuator_trnid[a, 0])
        if trn == mujoco.mjtTrn.mjTRN_JOINT:
            driven.add(target)
        elif trn == mujoco.mjtTrn.mjTRN_TENDON:
            adr, num = model.tendon_adr[target], model.tendon_num[target]
            driven.update(
                int(model.wrap_objid[w])
                for w in range(adr, adr + num)
                if model.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT
            )
    for e in range(model.neq):
        if model.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT:
            driven.add(int(model.eq_obj1id[e]))
    return tuple(n for n in joint_names if model.joint(n).id not in driven)


class ActuatorMap(NamedTuple):
    """How one robot's joint targets drive its actuators in a compiled scene.

    Attributes:
        joint_names: the robot's joints (without the prefix), the order of everything.
        joint_ids: (n,) their joint ids in the scene model.
        qpos_adr: (n,) their qpos addresses.
        dof_adr: (n,) their dof addresses.
        limits: (n, 2) [rad] their ranges (±inf where unlimited).
        actuator_ids: (a,) the robot's actuators (names with the prefix).
        ctrl_from_q: (a, n) ``ctrl = ctrl_from_q @ q``: each actuator's length at the
            joint targets (joint gear, or the fixed tendon's coefficients).
        ctrl_lo: (a,) lower control limits (-inf where unlimited).
        ctrl_hi: (a,) upper control limits (inf where unlimited).
    """

    joint_names: tuple[str, ...]
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    limits: np.ndarray
    actuator_ids: np.ndarray
    ctrl_from_q: np.ndarray
    ctrl_lo: np.ndarray
    ctrl_hi: np.ndarray


def actuator_map(m: mujoco.MjModel, prefix: str, joint_names: tuple[str, ...]) -> ActuatorMap:
    """The `ActuatorMap` of the robot whose names carry ``prefix`` in scene model ``m``.

    Raises:
        SimulationError: an actuator whose transmission is not a robot joint or a fixed
            tendon of robot joints.
    """
    ids = np.array([m.joint(prefix + n).id for n in joint_names], dtype=int)
    lim = m.jnt_range[ids].copy()
    lim[~m.jnt_limited[ids].astype(bool)] = (-np.inf, np.inf)
    col = {int(j): i for i, j in enumerate(ids)}
    act = [a for a in range(m.nu) if m.actuator(a).name.startswith(prefix)]
    a_mat = np.zeros((len(act), len(ids)))
    for row, a in enumerate(act):
        gear = float(m.actuator_gear[a, 0])
        trn, target = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
        if trn == mujoco.mjtTrn.mjTRN_JOINT and target in col:
            a_mat[row, col[target]] = gear
        elif trn == mujoco.mjtTrn.mjTRN_TENDON:
            adr, num = m.tendon_adr[target], m.tendon_num[target]
            for w in range(adr, adr + num):
                if m.wrap_type[w] != mujoco.mjtWrap.mjWRAP_JOINT or m.wrap_objid[w] not in col:
                    raise SimulationError(
                        f"actuator {m.actuator(a).name!r} drives a tendon that is not a "
                        "fixed tendon of the robot's joints; only joint and fixed-tendon "
                        "position actuators are supported"
                    )
                a_mat[row, col[int(m.wrap_objid[w])]] += gear * float(m.wrap_prm[w])
        else:
            raise SimulationError(
                f"actuator {m.actuator(a).name!r} has a transmission this simulation "
                "does not map (only joints and fixed tendons)"
            )
    limited = m.actuator_ctrllimited[act].astype(bool)
    lo = np.where(limited, m.actuator_ctrlrange[act, 0], -np.inf)
    hi = np.where(limited, m.actuator_ctrlrange[act, 1], np.inf)
    return ActuatorMap(
        tuple(joint_names),
        ids,
        m.jnt_qposadr[ids].copy(),
        m.jnt_dofadr[ids].copy(),
        lim,
        np.array(act, dtype=int),
        a_mat,
        lo,
        hi,
    )


__all__ = [
    "ActuatorMap",
    "actuator_map",
    "add_fallback_actuators",
    "compensate_gravity",
    "undriven_joints",
]
