"""Fingertip retargeting: differential IK with mink on the robot's fingertip sites.

Per frame, warm-started from the last command sent: position tasks (mink `FrameTask` with
zero orientation cost) pull each fingertip site to its scaled human target in the palm
frame, a small posture task (1e-3) regularises toward the neutral pose, joint couplings of
the config are equality constraints, and the QP (daqp) respects `ConfigurationLimit`,
`CollisionAvoidanceLimit` between fingertips and phalanges, and a `VelocityLimit` for
teleoperation. At most ``ik.max_iterations`` iterations run per frame (fewer once every tip
is within ``ik.converge_tolerance``). When the IK stalls (a tip far off while the joints
barely move, typically pinned at a limit), the stalled fingers restart from the neutral
pose (then from mid-range) and the best result is kept. Joints in ``freeze`` (the Shadow
wrist) are welded out of the IK model.
Units: m, rad, s.
"""

from __future__ import annotations

import daqp
import mink
import mujoco
import numpy as np

from handbridge.errors import RetargetConfigError
from handbridge.retarget.config import CouplingSpec, RetargetConfig
from handbridge.retarget.retargeter import Retargeter
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.safety import boxes_within

PROGRESS_TOLERANCE = 1e-4
"""[m] an iteration that improves no tip by more than this ends the frame's iterations."""

RESTART_COOLDOWN = 10
"""Frames to wait after a restart before the next one (unreachable targets stall often)."""


class JointCouplingTask(mink.Task):
    """``q[joint] - ratio * q[follows] - offset = 0`` for each coupling (used as an equality
    constraint of the IK QP)."""

    def __init__(self, model: mujoco.MjModel, couplings: tuple[CouplingSpec, ...]) -> None:
        m = model
        k = len(couplings)
        super().__init__(cost=np.ones(k), gain=1.0)
        self.k = k
        self._qa = np.array([m.jnt_qposadr[m.joint(c.joint).id] for c in couplings], int)
        self._qb = np.array([m.jnt_qposadr[m.joint(c.follows).id] for c in couplings], int)
        va = np.array([m.jnt_dofadr[m.joint(c.joint).id] for c in couplings], int)
        vb = np.array([m.jnt_dofadr[m.joint(c.follows).id] for c in couplings], int)
        self._ratio = np.array([c.ratio for c in couplings])
        self._offset = np.array([c.offset for c in couplings])
        jac = np.zeros((k, m.nv))
        jac[np.arange(k), va] = 1.0
        jac[np.arange(k), vb] -= self._ratio
        self._jac = jac

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        q = configuration.q
        return np.asarray(q[self._qa] - self._ratio * q[self._qb] - self._offset)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        return self._jac


class BoxFilteredCollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's `CollisionAvoidanceLimit` with a tighter broad phase: after mink's bounding-
    sphere test, pairs whose world-aligned bounding boxes (from each geom's local AABB,
    ``model.geom_aabb``) are farther apart than the detection distance on some axis are
    dropped too. Both boxes enclose their geoms, so no pair that could produce a
    constraint is dropped; the constraint is unchanged, the per-pair distance queries
    (the cost of an IK step on hands with many close boxes or meshes) are fewer. It
    extends mink 1.3's broad-phase hook (``_broadphase_survivors``); a test checks that
    the constraint equals mink's own.
    """

    def __init__(self, model: mujoco.MjModel, *args: object, **kwargs: object) -> None:
        super().__init__(model, *args, **kwargs)  # type: ignore[arg-type]
        pairs = np.array(self.geom_id_pairs, dtype=int).reshape(-1, 2)
        self._g1, self._g2 = pairs[:, 0], pairs[:, 1]

    def _broadphase_survivors(self, data: mujoco.MjData) -> np.ndarray:
        idx = np.asarray(super()._broadphase_survivors(data), dtype=int)
        if idx.size == 0:
            return idx
        near = boxes_within(
            self.model, data, self._g1[idx], self._g2[idx], self.collision_detection_distance
        )
        return idx[near]


class FingertipPositionTask(mink.Task):
    """Positions of k sites in the world frame, stacked: error (3k,) [m] = p - target,
    Jacobian (3k, nv) from ``mj_jacSite``. Equivalent to k mink `FrameTask`s with zero
    orientation cost, at a fraction of the cost (no SE(3) logs for unused rows)."""

    def __init__(self, model: mujoco.MjModel, sites: np.ndarray, cost: float) -> None:
        k = 3 * len(sites)
        super().__init__(cost=np.full(k, float(cost)), gain=1.0)
        self.k = k
        self.sites = np.asarray(sites, dtype=int)
        self.targets = np.zeros((len(sites), 3))
        self._jac = np.zeros((k, model.nv))
        self._jacp = np.zeros((3, model.nv))

    def set_targets(self, targets: np.ndarray) -> None:
        """(k, 3) [m] world-frame targets of the sites."""
        self.targets = np.array(targets, dtype=float).reshape(len(self.sites), 3)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        pos = configuration.data.site_xpos[self.sites]
        return np.asarray((pos - self.targets).reshape(-1))

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        m, d = configuration.model, configuration.data
        for i, site in enumerate(self.sites):
            mujoco.mj_jacSite(m, d, self._jacp, None, int(site))
            self._jac[3 * i : 3 * i + 3] = self._jacp
        return self._jac


class FingertipRetargeter(Retargeter):
    """Fingertip position retargeting with mink (see the module docstring)."""

    method = "fingertip"

    def __init__(self, config: RetargetConfig, robot: RobotHand | None = None) -> None:
        if config.kind != "hand":
            raise RetargetConfigError(f"fingertip retargeting needs a hand, {config.name!r} is not")
        super().__init__(config, robot)
        ik = config.ik
        self.ik_robot = self.robot.frozen(config.freeze_dict)
        m = self.ik_robot.model
        self._ik_idx = self.robot.joint_indices(self.ik_robot.joint_names)
        self._ik_qadr = self.ik_robot.qpos_adr
        self.configuration = mink.Configuration(m)
        # The palm is fixed in the IK model (frozen joints are welded, and may be merged
        # away with the palm by MuJoCo's static-body fusing): take its pose from the full
        # model at the neutral pose; both models share the world frame.
        full = mujoco.MjData(self.robot.model)
        self.robot.qpos_from_q(self.neutral, full.qpos)
        mujoco.mj_kinematics(self.robot.model, full)
        palm = self.robot.body_id(config.palm_body or self.robot.model.body(1).name)
        self._palm_pos = full.xpos[palm].copy()
        self._palm_rot = full.xmat[palm].reshape(3, 3).copy()
        self._ik_sites = np.array([self.ik_robot.site_id(s) for s in config.tip_sites], int)
        self.tip_task = FingertipPositionTask(m, self._ik_sites, ik.position_cost)
        self.posture = mink.PostureTask(m, cost=ik.posture_cost)
        self._neutral_ik = self.neutral[self._ik_idx].copy()
        q0 = m.qpos0.copy()
        q0[self._ik_qadr] = self._neutral_ik
        self.posture.set_target(q0)
        self._q0_ik = q0
        self.tasks: list[mink.Task] = [self.tip_task, self.posture]
        pairs = [(self._geoms(a), self._geoms(b)) for a, b in config.collision.pairs]
        pairs = [(a, b) for a, b in pairs if a and b]
        if config.collision.all_pairs:
            listed = {tuple(sorted((x, y))) for a, b in pairs for x in a for y in b}
            pairs += [
                ([int(g1)], [int(g2)])
                for g1, g2 in self.ik_robot.collision_pairs()
                if (int(g1), int(g2)) not in listed
            ]
        self._conf_limit = mink.ConfigurationLimit(m)
        self.limits_offline: list[mink.Limit] = [self._conf_limit]
        self._collision_limit: BoxFilteredCollisionLimit | None = None
        if pairs:
            self._collision_limit = BoxFilteredCollisionLimit(
                m,
                pairs,
                gain=config.collision.gain,
                minimum_distance_from_collisions=config.collision.min_distance,
                collision_detection_distance=config.collision.detection_distance,
            )
            self.limits_offline.append(self._collision_limit)
        self.limits = list(self.limits_offline)
        if ik.velocity_limit is not None:
            vel = {name: ik.velocity_limit for name in self.ik_robot.joint_names}
            self.limits.append(mink.VelocityLimit(m, vel))
        self.constraints: list[mink.Task] = []
        if config.couplings:
            self.constraints.append(JointCouplingTask(m, config.couplings))
        self._dt = 1.0 / (ik.rate * ik.max_iterations)
        self._cooldown = 0
        self._tip_chains = self._chains(self._ik_sites)
        lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
        mid = self._q0_ik.copy()
        limited = m.jnt_limited.astype(bool)
        mid[m.jnt_qposadr[limited]] = 0.5 * (lo + hi)[limited]
        self._mid_ik = mid
        self._targets_world = np.zeros((len(self._ik_sites), 3))
        limited = m.jnt_limited.astype(bool)
        self._dof_lower = np.full(m.nv, -1e30)
        self._dof_upper = np.full(m.nv, 1e30)
        dof = m.jnt_dofadr[limited]
        self._dof_lower[dof] = m.jnt_range[limited, 0]
        self._dof_upper[dof] = m.jnt_range[limited, 1]
        self._step_teleop = ik.max_step
        if ik.velocity_limit is not None:
            self._step_teleop = min(ik.max_step, ik.velocity_limit * self._dt)
        self.configuration.update(self._q0_ik)

    def _chains(self, sites: np.ndarray) -> np.ndarray:
        """(k, nq) bool: the qpos entries that move each site (its body's ancestors)."""
        m = self.ik_robot.model
        out = np.zeros((len(sites), m.nq), dtype=bool)
        for i, site in enumerate(sites):
            b = int(m.site_bodyid[site])
            while b > 0:
                for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                    out[i, m.jnt_qposadr[j]] = True
                b = int(m.body_parentid[b])
        return out

    def _geoms(self, bodies: tuple[str, ...]) -> list[int]:
        m = self.ik_robot.model
        ids = {self.ik_robot.body_id(b) for b in bodies}
        return [
            g
            for g in range(m.ngeom)
            if int(m.geom_bodyid[g]) in ids and (m.geom_contype[g] or m.geom_conaffinity[g])
        ]

    def _reset_solver(self) -> None:
        if hasattr(self, "configuration"):
            self.configuration.update(self._q0_ik)
            self._cooldown = 0

    def _tip_error_ik(self) -> np.ndarray:
        pos = self.configuration.data.site_xpos[self._ik_sites]
        return np.asarray(np.linalg.norm(pos - self._targets_world, axis=1))

    def _iterate(self, n: int, limits: list[mink.Limit]) -> tuple[np.ndarray, float]:
        """Run up to ``n`` IK iterations; returns (tip errors, size of the last step [rad],
        0 when the last iteration made no progress)."""
        ik = self.config.ik
        conf = self.configuration
        err = self._tip_error_ik()
        step = 0.0
        for _ in range(n):
            if err.max() <= ik.converge_tolerance:
                break
            v = self._velocity(limits, teleop=limits is self.limits)
            conf.integrate_inplace(v, self._dt)
            step = float(np.max(np.abs(v))) * self._dt
            new_err = self._tip_error_ik()
            progress = float(np.max(err - new_err))
            err = new_err
            if progress < PROGRESS_TOLERANCE:  # best effort reached (unreachable target)
                step = 0.0
                break
        return err, step

    def _velocity(self, limits: list[mink.Limit], teleop: bool) -> np.ndarray:
        """One IK step [rad/s]. With daqp, the QP is assembled here from the same mink
        tasks and limits, with the configuration and velocity limits passed as daqp's
        native box bounds (the same inequalities as mink's `ConfigurationLimit` and
        `VelocityLimit`, which qpsolvers would stack as 2n general rows); other solvers go
        through `mink.solve_ik`."""
        ik = self.config.ik
        conf = self.configuration
        if ik.solver != "daqp":
            return mink.solve_ik(
                conf,
                self.tasks,
                self._dt,
                ik.solver,
                damping=ik.damping,
                limits=limits,
                constraints=self.constraints or None,
            )
        nv = conf.model.nv
        dt = self._dt
        jac = self.tip_task.compute_jacobian(conf)
        err = self.tip_task.compute_error(conf)
        c2 = ik.position_cost**2
        hess = c2 * (jac.T @ jac)
        grad = c2 * (err @ jac)
        q = conf.data.qpos  # hinge/slide joints only: qpos and dof indices coincide
        cp2 = ik.posture_cost**2
        hess.flat[:: nv + 1] += cp2 + ik.damping
        grad += cp2 * (q - self._q0_ik)  # posture task toward neutral
        step = self._step_teleop if teleop else ik.max_step
        gain = self._conf_limit.gain
        lower = np.maximum(gain * (self._dof_lower - q), -step)
        upper = np.minimum(gain * (self._dof_upper - q), step)
        rows, ups = [], []
        if self._collision_limit is not None:
            cons = self._collision_limit.compute_qp_inequalities(conf, dt)
            if not cons.inactive and cons.G is not None and cons.h is not None:
                finite = np.isfinite(cons.h)
                rows.append(cons.G[finite])
                ups.append(cons.h[finite])
        mineq = sum(len(u) for u in ups)
        for task in self.constraints:
            rows.append(task.compute_jacobian(conf))
            ups.append(-task.gain * task.compute_error(conf))
        ntot = sum(len(u) for u in ups)
        a_tot = np.vstack(rows) if rows else np.zeros((0, nv))
        b_upper = np.concatenate([upper, *ups])
        b_lower = np.concatenate([lower, np.full(ntot, -1e30)])
        b_lower[nv + mineq :] = b_upper[nv + mineq :]
        sense = np.zeros(nv + ntot, dtype=np.intc)
        sense[nv + mineq :] = 5  # equality rows
        x, _, exitflag, _ = daqp.solve(hess, grad, a_tot, b_upper, b_lower, sense)
        if exitflag <= 0:
            raise mink.NoSolutionFound("daqp")
        return np.asarray(x) / dt

    def _solve(
        self, targets: np.ndarray, keypoints: np.ndarray
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        ik = self.config.ik
        world = self._palm_pos + targets @ self._palm_rot.T
        self._targets_world = world
        self.tip_task.set_targets(world)
        conf = self.configuration
        flags: tuple[str, ...] = ()
        try:
            err, step = self._iterate(ik.max_iterations, self.limits)
        except mink.NoSolutionFound:
            err, step = self._tip_error_ik(), 0.0
        self._cooldown = max(0, self._cooldown - 1)
        stalled = err > ik.stall_error
        if (
            stalled.any()
            and step < ik.stall_step
            and ik.restart_iterations > 0
            and self._cooldown == 0
        ):
            flags = self._restart(stalled, err)
        q = self.neutral.copy()
        q[self._ik_idx] = conf.q[self._ik_qadr]
        return q, flags

    def _restart(self, stalled: np.ndarray, err: np.ndarray) -> tuple[str, ...]:
        """Re-solve the stalled fingers from the neutral pose, then from mid-range (their
        joints only; the other fingers keep their solution); keep the best result."""
        conf = self.configuration
        warm_q = conf.q.copy()
        best_q, best = warm_q, float(err.sum())
        mask = self._tip_chains[stalled].any(axis=0)
        for seed in (self._q0_ik, self._mid_ik):
            conf.update(np.where(mask, seed, warm_q))
            try:
                err2, _ = self._iterate(self.config.ik.restart_iterations, self.limits_offline)
            except mink.NoSolutionFound:
                continue
            if float(err2.sum()) < best - PROGRESS_TOLERANCE:
                best_q, best = conf.q.copy(), float(err2.sum())
        self._cooldown = RESTART_COOLDOWN
        conf.update(best_q)
        return ("restarted",) if best_q is not warm_q else ("stalled",)

    def _after_safety(self, q: np.ndarray) -> None:
        qi = self._q0_ik.copy()
        qi[self._ik_qadr] = q[self._ik_idx]
        if not np.array_equal(qi, self.configuration.q):
            self.configuration.update(qi)


__all__ = [
    "BoxFilteredCollisionLimit",
    "FingertipPositionTask",
    "FingertipRetargeter",
    "JointCouplingTask",
]
