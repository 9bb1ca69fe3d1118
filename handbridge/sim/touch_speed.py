"""A robot link that meets the object stops sinking in: its approach speed is arrested.

MuJoCo's contacts are soft: a contact appears once the geoms overlap, and its time
constant (the object's ``solref``, 4 ms) then stops the link over a few steps, however
light it is. An Allegro fingertip (about 20 g of effective mass) closing on the cube at
0.4-0.5 m/s met it 0.3 mm deep and went on to 1.1 mm at 3-6 N (pick run Allegro cube 302,
closed loop); the bounded push (`handbridge.sim.force_limit`) cannot act there, the force
is small, the depth comes from the speed.

`TouchSpeedLimit` treats the part of a robot-object contact's approach speed above
``speed`` as a plastic impact: after a physics step, for each robot-object contact whose
robot point moves into the object faster than ``speed`` (relative to the object's point),
it applies the impulse along the contact normal that leaves exactly ``speed`` (through the
joint-space inertia, so the robot and the free object share it as in a collision), one
contact after the other. Contacts that approach slowly, rest or separate are left alone,
and so are all other contacts (the table, the robot's own).

Units: m, s, kg.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from handbridge.errors import SimulationError


def check_touch_speed(speed: float | None) -> None:
    """Raise `SimulationError` unless ``speed`` is None or a finite number >= 0 [m/s]."""
    if speed is None:
        return
    if (
        isinstance(speed, bool)
        or not isinstance(speed, int | float)
        or not (math.isfinite(speed) and speed >= 0)
    ):
        raise SimulationError(
            f"touch_speed must be a finite number >= 0 [m/s] or None; got {speed!r}"
        )


class TouchSpeedLimit:
    """The approach-speed arrest of one robot's contacts with the object (see the module
    docstring).

    Args:
        model: the compiled scene.
        robot_geoms, object_geoms: (ngeom,) bool masks.
        speed: [m/s] the fastest a robot point may keep moving into the object once they
            touch.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot_geoms: np.ndarray,
        object_geoms: np.ndarray,
        speed: float,
    ) -> None:
        check_touch_speed(speed)
        self.model = model
        self.speed = float(speed)
        self._robot, self._object = robot_geoms, object_geoms
        self._jac_robot = np.zeros((3, model.nv))
        self._jac_object = np.zeros((3, model.nv))
        self._minv_jt = np.zeros((1, model.nv))
        self.arrests = 0
        """How many contact impulses were applied so far (for diagnostics)."""

    def _normal_row(
        self, data: mujoco.MjData, c: int, obj2: bool, robot_geom: int, object_geom: int
    ) -> np.ndarray:
        """(nv,) the rate at which contact ``c``'s robot point moves into the object's point
        per unit of each dof's velocity."""
        m = self.model
        normal = data.contact.frame[c, :3] * (1.0 if obj2 else -1.0)
        pos = data.contact.pos[c]
        mujoco.mj_jac(m, data, self._jac_robot, None, pos, m.geom_bodyid[robot_geom])
        mujoco.mj_jac(m, data, self._jac_object, None, pos, m.geom_bodyid[object_geom])
        return normal @ (self._jac_robot - self._jac_object)

    def apply(self, data: mujoco.MjData) -> int:
        """Arrest the fast-approaching robot-object contacts in ``data`` now (its ``qvel``
        changes in place); returns how many were arrested."""
        n = data.ncon
        if n == 0:
            return 0
        geom = data.contact.geom[:n]
        g1, g2 = geom[:, 0], geom[:, 1]
        obj2 = self._robot[g1] & self._object[g2]
        obj1 = self._object[g1] & self._robot[g2]
        sel = np.flatnonzero((obj1 | obj2) & (data.contact.dist[:n] <= 0))
        done = 0
        for c in sel:
            robot_geom, object_geom = (
                (int(g1[c]), int(g2[c])) if obj2[c] else (int(g2[c]), int(g1[c]))
            )
            row = self._normal_row(data, int(c), bool(obj2[c]), robot_geom, object_geom)
            approach = float(row @ data.qvel)
            if approach <= self.speed:
                continue
            self._minv_jt[0] = row
            mujoco.mj_solveM(self.model, data, self._minv_jt, self._minv_jt)
            weight = float(row @ self._minv_jt[0])
            if weight <= 0:
                continue
            data.qvel -= self._minv_jt[0] * ((approach - self.speed) / weight)
            done += 1
        self.arrests += done
        return done

    def step(self, data: mujoco.MjData, nstep: int = 1) -> None:
        """``nstep`` physics steps, each one's fast touches arrested at its start (the
        contacts of its positions, before it integrates)."""
        m = self.model
        for _ in range(nstep):
            mujoco.mj_step1(m, data)
            if self.apply(data):
                mujoco.mj_fwdVelocity(m, data)  # the velocities' terms, for the new qvel
            mujoco.mj_step2(m, data)


__all__ = ["TouchSpeedLimit", "check_touch_speed"]
