"""A bounded push of a simulated robot hand's fingers into the object they touch.

A position servo pushes with ``kp`` times its tracking error, whatever the finger touches.
Through a finger curled round the object the force at a contact is that torque over the
contact's lever about the joint, and the lever can be a few mm: a LEAP finger (``kp`` 3 N
m/rad, no ``forcerange`` in its model) wrapping the cube against the palm pressed its
middle phalanx into it with 85-140 N at joint torques under 1 N m, and the object's 4 ms
contacts let it sink 1.4 mm, past the 1 mm contact margin (pick run LEAP cube 304,
closed loop). A 100 g object needs a few N of squeeze, not 50.

`ContactForceLimit` bounds, while the robot touches the object, each actuator's torque in
the direction that pushes a contact deeper: for the actuator's lever ``l`` at a contact
(the normal force's torque per N on the actuator: ``A J^T n``, ``A`` the actuators' map
of the joints, ``J`` the contact point's Jacobian, ``n`` the inward normal), its force
range becomes at most ``force |l|`` that way (at the contact of the largest lever), and
stays the model's the other way; so a servo whose target lies inside the object pushes
each contact with about ``force`` at most, however small the lever, and is free to open.
The ranges are set again every few physics steps (`HandSimulation` does, between the
floating base's target moves) and are the model's own again once nothing touches. The
grasp's squeeze (`handbridge.sim.grasp.GraspConfig.force`, 5 N split over a finger's
contacts) stays within it.

Units: N, m, N m.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from handbridge.errors import SimulationError


def check_finger_force(force: float | None) -> None:
    """Raise `SimulationError` unless ``force`` is None or a finite number > 0 [N]."""
    if force is None:
        return
    if (
        isinstance(force, bool)
        or not isinstance(force, int | float)
        or not (math.isfinite(force) and force > 0)
    ):
        raise SimulationError(
            f"finger_force must be a finite number > 0 [N] or None; got {force!r}"
        )


class ContactForceLimit:
    """The contact-aware force ranges of one robot's actuators (see the module docstring).

    Args:
        model: the compiled scene (its actuator force ranges are changed in place).
        actuator_ids: (a,) the robot's actuators.
        ctrl_from_q: (a, n) the actuators' lengths as a linear map of the robot's joints
            (`handbridge.sim.actuators.ActuatorMap.ctrl_from_q`).
        dof_adr: (n,) the robot's joints' dof addresses.
        robot_geoms, object_geoms: (ngeom,) bool masks.
        force: [N] the most an actuator pushes any one contact by itself.
        margin: [m] contacts up to this distance apart count as touching.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        actuator_ids: np.ndarray,
        ctrl_from_q: np.ndarray,
        dof_adr: np.ndarray,
        robot_geoms: np.ndarray,
        object_geoms: np.ndarray,
        force: float,
        margin: float = 0.0,
    ) -> None:
        check_finger_force(force)
        self.model = model
        self.force = float(force)
        self.margin = float(margin)
        self._act = np.asarray(actuator_ids, dtype=int)
        self._map = np.asarray(ctrl_from_q, dtype=float)
        self._dofs = np.asarray(dof_adr, dtype=int)
        self._robot, self._object = robot_geoms, object_geoms
        m = model
        limited = m.actuator_forcelimited[self._act].astype(bool)
        self._lo = np.where(limited, m.actuator_forcerange[self._act, 0], -np.inf)
        self._hi = np.where(limited, m.actuator_forcerange[self._act, 1], np.inf)
        self._limited = limited
        self._jac = np.zeros((3, m.nv))
        self.active = False
        """Whether the ranges are narrowed now (the robot touched the object at the last
        `update`)."""

    def levers(self, data: mujoco.MjData) -> np.ndarray:
        """(c, a) [m] each actuator's lever at each robot-object contact now (the normal
        force's torque per N pushing into the object, ``A J^T n``)."""
        n = data.ncon
        if n == 0:
            return np.zeros((0, self._act.size))
        geom = data.contact.geom[:n]
        g1, g2 = geom[:, 0], geom[:, 1]
        obj2 = self._robot[g1] & self._object[g2]
        obj1 = self._object[g1] & self._robot[g2]
        sel = np.flatnonzero((obj1 | obj2) & (data.contact.dist[:n] <= self.margin))
        out = np.zeros((sel.size, self._act.size))
        m = self.model
        for row, c in enumerate(sel):
            robot_geom = int(g1[c] if obj2[c] else g2[c])
            # The contact frame's normal points from geom1 to geom2: into the object
            # when the object is geom2.
            normal = data.contact.frame[c, :3] * (1.0 if obj2[c] else -1.0)
            mujoco.mj_jac(m, data, self._jac, None, data.contact.pos[c], m.geom_bodyid[robot_geom])
            out[row] = self._map @ (self._jac[:, self._dofs].T @ normal)
        return out

    def update(self, data: mujoco.MjData) -> None:
        """Set the robot's actuator force ranges for the contacts in ``data`` now."""
        m = self.model
        levers = self.levers(data)
        if levers.shape[0] == 0:
            if self.active:
                self.restore()
            return
        # Per actuator, the contact of the largest lever decides.
        worst = levers[np.argmax(np.abs(levers), axis=0), np.arange(self._act.size)]
        bound = self.force * np.abs(worst)
        pushes = np.abs(worst) > 0
        hi = np.where(pushes & (worst > 0), np.minimum(self._hi, bound), self._hi)
        lo = np.where(pushes & (worst < 0), np.maximum(self._lo, -bound), self._lo)
        m.actuator_forcerange[self._act, 0] = np.where(np.isfinite(lo), lo, -1e10)
        m.actuator_forcerange[self._act, 1] = np.where(np.isfinite(hi), hi, 1e10)
        m.actuator_forcelimited[self._act] = 1
        self.active = True

    def restore(self) -> None:
        """The model's own force ranges again."""
        m = self.model
        m.actuator_forcelimited[self._act] = self._limited.astype(np.uint8)
        m.actuator_forcerange[self._act, 0] = np.where(self._limited, self._lo, 0.0)
        m.actuator_forcerange[self._act, 1] = np.where(self._limited, self._hi, 0.0)
        self.active = False


__all__ = ["ContactForceLimit", "check_finger_force"]
