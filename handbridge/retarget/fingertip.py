"""Fingertip retargeting: differential IK with mink on the robot's fingertip sites.

Per frame, warm-started from the last command sent: position tasks (mink `FrameTask` with
zero orientation cost) pull each fingertip site to its scaled human target in the palm
frame, a small posture task (1e-3) regularises toward the neutral pose, joint couplings of
the config are equality constraints, and the QP (daqp) respects `ConfigurationLimit`,
`CollisionAvoidanceLimit` between fingertips and phalanges, and a `VelocityLimit` for
teleoperation. At most ``ik.max_iterations`` iterations run per frame (fewer once every tip
is within ``ik.converge_tolerance``). When the IK stalls (a tip far off while the joints
barely move, typically pinned at a limit), the stalled fingers restart from a few seeds
(the neutral pose, mid-range, a quarter of the range from each end; first the seed that
last got the finger out) until one gets every stalled finger within ``ik.stall_error``,
and the best result is kept; a finger whose restart found nothing better waits
`RESTART_HOLD` frames before its next (and until its target has moved). Joints in
``freeze`` (the Shadow wrist) are welded out of the IK model.

Where the fingers share no joint (``ik.finger_search``, every shipped hand), the same
problem without the collision rows separates into one small problem per finger, and
`handbridge.retarget.finger_search` solves those exactly, compiled, with a global search
over each finger's joint box in place of the stall restarts. Only the fingers that this
would bring closer than ``collision.min_distance`` to a guarded geom (and closer than they
were) take the QP iterations above, from the warm start, with the others in place.
The pieces live beside this module, as in mink: the tasks (`ik_tasks`), the collision
limit (`collision_limit`), the compiled QP kernels (`qp_kernels`); the retargeter is built
from them by the small builders below. Units: m, rad.
"""

from __future__ import annotations

from typing import NamedTuple

import daqp
import mink
import mujoco
import numpy as np

from handbridge.errors import RetargetConfigError
from handbridge.retarget.collision_limit import BoxFilteredCollisionLimit
from handbridge.retarget.config import RetargetConfig
from handbridge.retarget.finger_search import FingerSearch
from handbridge.retarget.ik_tasks import FingertipPositionTask, JointCouplingTask
from handbridge.retarget.qp_kernels import (
    JointLayout,
    QPState,
    QPWeights,
    qp_problem,
    qp_terms,
    row_bounds,
    step_bounds,
)
from handbridge.retarget.retargeter import Retargeter
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.settings import CollisionGuard, IKSettings

PROGRESS_TOLERANCE = 1e-4
"""[m] an iteration that improves no tip by more than this ends the frame's iterations."""

SWITCH_MARGIN = 0.002
"""[m] a finger moves to the global search's best start when that beats its warm start
by this much (or by `SWITCH_FRACTION` of the warm start's error, whichever is more): a
hysteresis, so that a finger between two equal minima does not flip back and forth."""

SWITCH_FRACTION = 0.05
"""See `SWITCH_MARGIN`."""

CLOSER = 1e-6
"""[m] a guarded pair is closer than before when its distance fell by more than this
(round-off moves pairs that stay put by ~1e-9 m)."""

RESTART_COOLDOWN = 30
"""Frames to wait after a restart before the next one (unreachable targets stall often; a
restart costs ~10x a frame, so at most one a second at 30 Hz keeps it out of the p95)."""

RESTART_HOLD = 90
"""Frames a finger whose restart found nothing better waits before its next restart, even
where its target has moved on (on the recorded two-hand replays, restarts that find nothing
follow one that found nothing 30-80 frames before; each costs ~10 ms)."""

RESTART_MOVE = 0.01
"""[m] a finger whose restart found nothing better is not restarted again until its target
has moved this far from where it was then (an unreachable target stalls every frame)."""


class QPBuffers(NamedTuple):
    """The daqp problem's arrays, reused across IK steps (no per-step allocation)."""

    tips: np.ndarray
    """(k, 3) [m] the tip points."""
    err: np.ndarray
    """(3k,) [m] the tip points' errors to their targets."""
    jac: np.ndarray
    """(3k, nv) [m/rad] the k tip points' Jacobian."""
    held: np.ndarray
    """(nv,) bool no dof held still (the QP's scope when it has none)."""
    hess: np.ndarray
    """(nv, nv) the QP's Hessian."""
    grad: np.ndarray
    """(nv,) the QP's gradient."""
    a_all: np.ndarray
    """(rows, nv) constraint rows: every guarded pair, then every coupling."""
    bu: np.ndarray
    """(nv + rows,) upper bounds: the step's box, then the rows'."""
    bl: np.ndarray
    """(nv + rows,) lower bounds, as ``bu``."""
    sense: np.ndarray
    """(nv + rows,) intc daqp's constraint kinds (0: inequality, 5: equality)."""

    @classmethod
    def allocate(cls, nv: int, tips: int, rows: int) -> QPBuffers:
        """Zeroed buffers for ``nv`` dofs, ``tips`` tip points and ``rows`` rows."""
        return cls(
            tips=np.zeros((tips, 3)),
            err=np.zeros(3 * tips),
            jac=np.zeros((3 * tips, nv)),
            held=np.zeros(nv, dtype=np.bool_),
            hess=np.zeros((nv, nv)),
            grad=np.zeros(nv),
            a_all=np.zeros((rows, nv)),
            bu=np.zeros(nv + rows),
            bl=np.zeros(nv + rows),
            sense=np.zeros(nv + rows, dtype=np.intc),
        )


def palm_pose(robot: RobotHand, q: np.ndarray, palm_body: str) -> tuple[np.ndarray, np.ndarray]:
    """(3,) [m] position and (3, 3) rotation of the palm body (default: body 1) in the
    world frame at joint values ``q`` of the full model.

    The palm is fixed in the IK model (frozen joints are welded, and may be merged away with
    the palm by MuJoCo's static-body fusing), so its pose comes from the full model; both
    models share the world frame."""
    full = mujoco.MjData(robot.model)
    robot.qpos_from_q(q, full.qpos)
    mujoco.mj_kinematics(robot.model, full)
    palm = robot.body_id(palm_body or robot.model.body(1).name)
    return full.xpos[palm].copy(), full.xmat[palm].reshape(3, 3).copy()


def tip_chains(model: mujoco.MjModel, sites: np.ndarray) -> np.ndarray:
    """(k, nq) bool: the qpos entries that move each site (its body's ancestors)."""
    m = model
    out = np.zeros((len(sites), m.nq), dtype=bool)
    for i, site in enumerate(sites):
        b = int(m.site_bodyid[site])
        while b > 0:
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                out[i, m.jnt_qposadr[j]] = True
            b = int(m.body_parentid[b])
    return out


def _geoms(robot: RobotHand, bodies: tuple[str, ...]) -> list[int]:
    """The colliding geoms (contype or conaffinity set) of ``bodies``."""
    m = robot.model
    ids = {robot.body_id(b) for b in bodies}
    return [
        g
        for g in range(m.ngeom)
        if int(m.geom_bodyid[g]) in ids and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]


def collision_limit(
    robot: RobotHand, collision: CollisionGuard
) -> BoxFilteredCollisionLimit | None:
    """The collision limit of the guarded pairs of ``collision`` on the IK model
    ``robot`` (listed body pairs, plus every pair MuJoCo may collide with ``all_pairs``);
    None when no pair is guarded."""
    pairs = [(_geoms(robot, a), _geoms(robot, b)) for a, b in collision.pairs]
    pairs = [(a, b) for a, b in pairs if a and b]
    if collision.all_pairs:
        listed = {tuple(sorted((x, y))) for a, b in pairs for x in a for y in b}
        pairs += [
            ([int(g1)], [int(g2)])
            for g1, g2 in robot.collision_pairs()
            if (int(g1), int(g2)) not in listed
        ]
    if not pairs:
        return None
    return BoxFilteredCollisionLimit(
        robot.model,
        pairs,
        gain=collision.gain,
        minimum_distance_from_collisions=collision.min_distance,
        collision_detection_distance=collision.detection_distance,
        allowed=robot.collision_pairs(),
    )


def restart_seeds(model: mujoco.MjModel, q0: np.ndarray) -> list[np.ndarray]:
    """(nq,) starts of a stalled finger's restart: the neutral pose ``q0``, mid-range, and
    a quarter of the range from each end (curled and open fingers, thumbs turned in and
    out); unlimited joints stay at ``q0``."""
    m = model
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    limited = m.jnt_limited.astype(bool)
    mid = q0.copy()
    mid[m.jnt_qposadr[limited]] = 0.5 * (lo + hi)[limited]
    quarter = [q0.copy(), q0.copy()]
    for frac, qs in zip((0.25, 0.75), quarter, strict=True):
        qs[m.jnt_qposadr[limited]] = (lo + frac * (hi - lo))[limited]
    return [q0, mid, *quarter]


def dof_bounds(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(nv,) lower and upper joint limits per dof [rad] (+-1e30 where unlimited)."""
    m = model
    limited = m.jnt_limited.astype(bool)
    lower = np.full(m.nv, -1e30)
    upper = np.full(m.nv, 1e30)
    dof = m.jnt_dofadr[limited]
    lower[dof] = m.jnt_range[limited, 0]
    upper[dof] = m.jnt_range[limited, 1]
    return lower, upper


def body_fingers(model: mujoco.MjModel, joints: JointLayout, chains: np.ndarray) -> np.ndarray:
    """(nbody,) int64 the finger (row of the tip ``chains``) each body belongs to; -1: the
    palm and the world."""
    m = model
    out = np.full(m.nbody, -1, dtype=np.int64)
    for b in range(m.nbody):
        adrs = m.jnt_qposadr[joints.chain[b]]
        hit = np.flatnonzero(chains[:, adrs].any(axis=1))
        if len(hit):
            out[b] = hit[0]
    return out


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
        self._palm_pos, self._palm_rot = palm_pose(self.robot, self.neutral, config.palm_body)
        self._ik_sites = np.array([self.ik_robot.site_id(s) for s in config.tip_sites], int)
        self._q0_ik = m.qpos0.copy()
        self._q0_ik[self._ik_qadr] = self.neutral[self._ik_idx]
        self._build_tasks(m, ik)
        self._build_limits(m, config)
        self._dt = 1.0 / (ik.rate * ik.max_iterations)
        self._cooldown = 0
        # Whether a stalled finger may restart now (a pair of hands that shares its restarts,
        # `PairRetargeter.solve`, clears it for one hand while the other restarts); the counts
        # of restarts run and of restarts due but not allowed, since construction.
        self.may_restart = True
        self.restarts = 0
        self.deferred = 0
        self._failed = np.full((len(self._ik_sites), 3), np.nan)
        # Per finger, frames left before a finger whose restart found nothing may restart.
        self._hold = np.zeros(len(self._ik_sites), dtype=np.int64)
        self._tip_chains = tip_chains(m, self._ik_sites)
        self._seeds = restart_seeds(m, self._q0_ik)
        # Per finger, the seed of its last successful restart (-1: none yet).
        self._seed_won = np.full(len(self._ik_sites), -1, dtype=np.int64)
        # Fingers share no joint (a fixed palm): restarts may be kept finger by finger.
        self._independent = bool(np.all(self._tip_chains.sum(axis=0) <= 1))
        self._targets_world = np.zeros((len(self._ik_sites), 3))
        self._dof_lower, self._dof_upper = dof_bounds(m)
        self.configuration.update(self._q0_ik)
        self._build_qp(m, ik)
        # The global search per finger (fingers sharing no joint; hinges only).
        self._search: FingerSearch | None = None
        if ik.finger_search and not FingerSearch.unsupported(m, self._tip_chains, config.couplings):
            self._search = FingerSearch(
                m, self._ik_sites, self._tip_chains, self._q0_ik, config.couplings
            )
        self._warm_distances: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # While set: (nv,) bool dofs the QP holds, (P,) bool guarded pairs it queries.
        self._qp_scope: tuple[np.ndarray, np.ndarray] | None = None
        self._body_finger = body_fingers(m, self._joints, self._tip_chains)
        self._pair_fingers = (
            np.zeros((0, 2), dtype=np.int64)
            if self._collision_limit is None
            else self._body_finger[self._collision_limit.pair_bodies]
        )
        self._load_kernels()

    def _load_kernels(self) -> None:
        """Call the compiled kernels of a frame once, at the neutral pose with its own
        fingertips as targets (no state kept): numba loads each kernel from its disk cache
        on its first call in a process (20-30 ms of CPU each), which would otherwise fall on
        the first frames that need it (a hand's first frame, its first constrained QP)."""
        ik = self.config.ik
        data = self.configuration.data
        qpos = data.qpos.copy()
        tips = data.site_xpos[self._ik_sites].copy()
        if self._search is not None:
            self._search.solve(qpos, tips, np.inf, ik.posture_cost)
        if ik.solver == "daqp":
            targets = self._targets_world
            self._targets_world = tips
            try:
                self._displacement(self._dof_lower, self._dof_upper)
            except mink.NoSolutionFound:
                pass
            finally:
                self._targets_world = targets

    def _build_tasks(self, m: mujoco.MjModel, ik: IKSettings) -> None:
        """The tip positions and the posture (the QP's cost), the couplings (its equality
        rows)."""
        self.tip_task = FingertipPositionTask(m, self._ik_sites, ik.position_cost)
        self.posture = mink.PostureTask(m, cost=ik.posture_cost)
        self.posture.set_target(self._q0_ik)
        self.tasks: list[mink.Task] = [self.tip_task, self.posture]
        self.constraints: list[mink.Task] = []
        if self.config.couplings:
            self.constraints.append(JointCouplingTask(m, self.config.couplings))

    def _build_limits(self, m: mujoco.MjModel, config: RetargetConfig) -> None:
        """The joint limits and the collision limit (offline), plus the velocity limit
        (teleoperation)."""
        self._conf_limit = mink.ConfigurationLimit(m)
        self.limits_offline: list[mink.Limit] = [self._conf_limit]
        self._collision_limit = collision_limit(self.ik_robot, config.collision)
        if self._collision_limit is not None:
            self.limits_offline.append(self._collision_limit)
        self.limits = list(self.limits_offline)
        if config.ik.velocity_limit is not None:
            vel = {name: config.ik.velocity_limit for name in self.ik_robot.joint_names}
            self.limits.append(mink.VelocityLimit(m, vel))

    def _build_qp(self, m: mujoco.MjModel, ik: IKSettings) -> None:
        """The compiled tip Jacobians' inputs (hinge and slide joints; else mj_jacSite) and
        the reused QP buffers: A rows for every guarded pair and coupling."""
        self._joints = JointLayout.of(m)
        self._need_com = not self._joints.hinge_only or ik.solver != "daqp"  # mj_jac needs it
        self._site_body = m.site_bodyid[self._ik_sites].astype(np.int64)
        rows = sum(len(task.cost) for task in self.constraints)
        if self._collision_limit is not None:
            rows += len(self._collision_limit.geom_id_pairs)
        self._qp = QPBuffers.allocate(m.nv, len(self._ik_sites), rows)
        self._loss_delta = 0.0 if ik.tip_loss_delta is None else float(ik.tip_loss_delta)
        self._qp_weights = QPWeights(
            delta=self._loss_delta,
            cost2=ik.position_cost**2,
            reg=ik.posture_cost**2 + ik.damping,
            posture2=ik.posture_cost**2,
            gain=float(self._conf_limit.gain),
        )

    def _reset_solver(self) -> None:
        if hasattr(self, "configuration"):
            self.configuration.update(self._q0_ik)
            self._cooldown = 0
            self._failed.fill(np.nan)
            self._hold.fill(0)
            self._seed_won.fill(-1)
            self._warm_distances = None

    def _tip_error_ik(self) -> np.ndarray:
        diff = self.configuration.data.site_xpos[self._ik_sites] - self._targets_world
        return np.asarray(np.sqrt((diff * diff).sum(axis=1)))  # np.linalg.norm, less overhead

    def _set_q(self, qpos: np.ndarray) -> None:
        """Move the IK model to ``qpos`` (what the QP linearises needs: kinematics, and the
        subtree centres of mass that ``mj_jac`` uses)."""
        d = self.configuration.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.configuration.model, d)
        if self._need_com:  # the compiled Jacobians need only the kinematics
            mujoco.mj_comPos(self.configuration.model, d)

    def _iterate(self, n: int, teleop: bool) -> tuple[np.ndarray, float]:
        """Run up to ``n`` IK iterations from the current configuration; returns (tip
        errors [m], size of the last step [rad], 0 when the last iteration made no
        progress). With ``teleop``, the joints stay within ``velocity_limit / rate`` of
        where the frame started. An iteration that makes the summed tip error worse is
        undone, and ends the frame's iterations, or (``ik.overshoot_shrink``) is retried
        with a smaller trust region until that falls below 1 % of ``ik.max_step``. The
        iterations also end once every tip is within ``ik.converge_tolerance`` or no tip
        improves by `PROGRESS_TOLERANCE`: warm-started frames mostly need one to three."""
        ik = self.config.ik
        conf = self.configuration
        qpos = conf.data.qpos
        if teleop and ik.velocity_limit is not None:
            reach = ik.velocity_limit / ik.rate
            box = (qpos - reach, qpos + reach)
        else:
            box = (self._dof_lower, self._dof_upper)
        err = self._tip_error_ik()
        step = 0.0
        radius = ik.max_step
        for _ in range(n):
            if err.max() <= ik.converge_tolerance:
                break
            q_before = qpos.copy()
            if ik.solver == "daqp":
                dq = self._displacement(box[0], box[1], radius)
                self._set_q(q_before + dq)
            else:
                limits = self.limits if teleop else self.limits_offline
                v = self._velocity(limits)
                conf.integrate_inplace(v, self._dt)
                dq = v * self._dt
            new_err = self._tip_error_ik()
            if new_err.sum() > err.sum() + PROGRESS_TOLERANCE:  # overshoot: undo
                self._set_q(q_before)
                if ik.overshoot_shrink == 0.0:
                    return err, 0.0
                radius *= ik.overshoot_shrink
                if radius < 0.01 * ik.max_step:  # the last accepted step says if it stalled
                    return err, step
                continue
            # Maxima of a few floats: exact in any order, and without numpy's per-call cost.
            step = max(map(abs, dq.tolist()))
            progress = max([a - b for a, b in zip(err.tolist(), new_err.tolist(), strict=True)])
            err = new_err
            if progress < PROGRESS_TOLERANCE:  # best effort reached (unreachable target)
                return err, 0.0
        return err, step

    def _velocity(self, limits: list[mink.Limit]) -> np.ndarray:
        """One IK step [rad/s] through `mink.solve_ik` (solvers other than daqp)."""
        ik = self.config.ik
        return mink.solve_ik(
            self.configuration,
            self.tasks,
            self._dt,
            ik.solver,
            damping=ik.damping,
            limits=limits,
            constraints=self.constraints or None,
        )

    def _displacement(
        self, lo: np.ndarray, hi: np.ndarray, radius: float | None = None
    ) -> np.ndarray:
        """One IK step dq (nv,) [rad] with daqp, assembled here from the same tasks as
        `mink.solve_ik` (tip positions, posture, damping; tips further than
        ``ik.tip_loss_delta`` weighted down, see `_qp_terms`): the joint limits (approached
        at the `ConfigurationLimit` gain), the trust region ``radius`` [rad] (default
        ``ik.max_step``) and the frame's bounds ``lo <= q + dq <= hi`` are daqp's native box
        bounds; the collision rows keep each guarded pair from closing by more than
        ``gain * (d - min_distance)`` (none once within ``min_distance``), mink's velocity
        damper on the step itself (mink's `CollisionAvoidanceLimit` bounds
        ``gain * (d - d_min) / dt`` per unit velocity); the couplings are equality rows.
        Buffers are reused across calls (no per-step allocation but daqp's)."""
        ik = self.config.ik
        conf = self.configuration
        d = conf.data
        nv = conf.model.nv
        radius = ik.max_step if radius is None else radius
        buf = self._qp
        bu, bl, sense, a_all = buf.bu, buf.bl, buf.sense, buf.a_all
        held, pairs = (buf.held, None) if self._qp_scope is None else self._qp_scope
        if self._joints.hinge_only:  # the whole QP but its rows in one compiled call
            qp_problem(
                QPState(d.site_xpos, d.xaxis, d.xanchor, d.qpos),
                self._ik_sites,
                self._site_body,
                self._targets_world,
                self._joints,
                self._q0_ik,
                self._dof_lower,
                self._dof_upper,
                lo,
                hi,
                held,
                self._qp_weights,
                radius,
                buf.tips,
                buf.err,
                buf.jac,
                buf.hess,
                buf.grad,
                bl,
                bu,
            )
        else:
            err = (d.site_xpos[self._ik_sites] - self._targets_world).reshape(-1)
            jac = self.tip_task.compute_jacobian(conf)  # (3k, nv)
            w = self._qp_weights
            q = d.qpos
            qp_terms(
                jac, err, w.delta, w.cost2, w.reg, w.posture2, q, self._q0_ik, buf.hess, buf.grad
            )
            # q itself is always feasible (a box may lag q): lower <= 0 <= upper.
            step_bounds(q, self._dof_lower, self._dof_upper, lo, hi, w.gain, radius, bl, bu)
            bl[:nv][held] = 0.0  # the other fingers hold still
            bu[:nv][held] = 0.0
        hess, grad = buf.hess, buf.grad
        m = 0
        if self._collision_limit is not None:
            _, dist = self._collision_limit.active_rows(d, pairs, a_all)
            m = len(dist)
            lim = self._collision_limit  # (called with no rows too: `_load_kernels` loads it)
            row_bounds(dist, lim.gain, lim.minimum_distance_from_collisions, nv, bl, bu, sense)
        for task in self.constraints:  # equality rows
            k = len(task.cost)
            a_all[m : m + k] = task.compute_jacobian(conf)
            bu[nv + m : nv + m + k] = -task.gain * task.compute_error(conf)
            bl[nv + m : nv + m + k] = bu[nv + m : nv + m + k]
            sense[nv + m : nv + m + k] = 5
            m += k
        x, _, exitflag, _ = daqp.solve(
            hess, grad, a_all[:m], bu[: nv + m], bl[: nv + m], sense[: nv + m]
        )
        if exitflag <= 0:
            raise mink.NoSolutionFound("daqp")
        return np.asarray(x)

    def _solve(
        self, targets: np.ndarray, keypoints: np.ndarray
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        world = self._palm_pos + targets @ self._palm_rot.T
        self._targets_world = world
        self.tip_task.set_targets(world)
        conf = self.configuration
        self._cooldown = max(0, self._cooldown - 1)
        np.maximum(self._hold - 1, 0, out=self._hold)
        flags = self._solve_fingers(world) if self._search is not None else self._qp_frame(world)
        q = self.neutral.copy()
        q[self._ik_idx] = conf.data.qpos[self._ik_qadr]
        return q, flags

    def _qp_frame(self, world: np.ndarray, fingers: np.ndarray | None = None) -> tuple[str, ...]:
        """The QP iterations of one frame from the current configuration, then, when some
        of the ``fingers`` (F,) bool (default all) stalled, their restart (`_restart`), or,
        while ``may_restart`` is False, none (the restart stays due: no cooldown, no
        `RESTART_MOVE` memory)."""
        ik = self.config.ik
        conf = self.configuration
        q_start = conf.data.qpos.copy()
        try:
            err, step = self._iterate(ik.max_iterations, teleop=True)
        except mink.NoSolutionFound:
            err, step = self._tip_error_ik(), 0.0
        stalled = err > ik.stall_error
        if fingers is not None:
            stalled &= fingers
        if ik.velocity_limit is not None:
            # A finger with a joint at the frame's speed limit is on its way, not stalled.
            reach = ik.velocity_limit / ik.rate
            at_box = np.abs(conf.data.qpos - q_start) >= reach - 1e-9
            stalled &= ~(self._tip_chains & at_box).any(axis=1)
        # A finger whose restart failed for a target near this one is not retried.
        moved = np.linalg.norm(world - self._failed, axis=1)
        stalled &= ~(moved <= RESTART_MOVE) & (self._hold == 0)
        if (
            stalled.any()
            and step < ik.stall_step
            and ik.restart_iterations > 0
            and self._cooldown == 0
        ):
            if not self.may_restart:  # the constrained-QP result stands; due next frame
                self.deferred += 1
                return ()
            self.restarts += 1
            return self._restart(stalled, err)
        return ()

    def _solve_fingers(self, world: np.ndarray) -> tuple[str, ...]:
        """One frame for fingers that share no joint: each finger's own optimum from the
        compiled search (`FingerSearch.solve`: the warm basin within the frame's reach,
        or a better basin, a restart). A finger that this brings closer to a guarded geom
        than ``collision.min_distance`` (and closer than it was) tries its basin's optimum
        beyond the frame's reach (the way round an obstacle may be blocked within it: a
        restart), and failing that goes back to the warm start and takes the constrained
        QP iterations (`_iterate`) from there, with the other fingers in place. Returns
        ``("restarted",)`` when a finger moved to another basin or beyond its reach."""
        assert self._search is not None
        ik = self.config.ik
        qpos = self.configuration.data.qpos
        warm = qpos.copy()
        reach = np.inf if ik.velocity_limit is None else ik.velocity_limit / ik.rate
        z, err, moved, jump, jump_err = self._search.solve(
            warm,
            world,
            reach,
            ik.posture_cost,
            margin=SWITCH_MARGIN,
            fraction=SWITCH_FRACTION,
        )
        q_try = warm.copy()
        self._search.write(z, q_try)
        self._set_q(q_try)
        restarted = moved.copy()
        close = self._closer_fingers(warm, q_try)
        # Blocked fingers whose basin's optimum beyond reach is much better try it.
        gain = jump_err < err - np.maximum(SWITCH_MARGIN, SWITCH_FRACTION * err)
        if (close & gain).any():
            self._search.write(jump, q_try, close & gain)
            self._set_q(q_try)
            still = self._closer_fingers(warm, q_try) & close
            restarted |= close & ~still
            close = still
        if close.any():
            chain = self._tip_chains[close].any(axis=0)
            q_try[chain] = warm[chain]
            self._set_q(q_try)
            self._warm_distances = None
            # The QP moves only these fingers, and queries only their pairs.
            moving = np.append(close, False)  # finger -1: the palm
            pf = self._pair_fingers
            self._qp_scope = (~chain, moving[pf[:, 0]] | moving[pf[:, 1]])
            try:
                flags = self._qp_frame(world, close)
            finally:
                self._qp_scope = None
            if bool(np.any(restarted & ~close)) and "restarted" not in flags:
                flags = ("restarted", *flags)
            return flags
        return ("restarted",) if bool(np.any(restarted & ~close)) else ()

    def _closer_fingers(self, warm: np.ndarray, now: np.ndarray) -> np.ndarray:
        """(F,) bool: the fingers in a guarded pair closer than ``collision.min_distance``
        at the IK model's current pose ``now`` and closer than at ``warm`` (those already
        that close may stay). Remembers those pairs at ``now``, for a call from there."""
        close = np.zeros(len(self._ik_sites), dtype=bool)
        lim = self._collision_limit
        if lim is None:
            return close
        data = self.configuration.data
        limit = lim.minimum_distance_from_collisions
        idx, after = lim.pairs_below(data, limit)
        cache = self._warm_distances
        self._warm_distances = (now.copy(), idx, after)
        if len(idx) == 0:
            return close
        if cache is not None and np.array_equal(cache[0], warm):
            # Pairs not listed at warm were not this close.
            known = dict(zip(cache[1].tolist(), cache[2].tolist(), strict=True))
            before = np.array([known.get(i, limit) for i in idx.tolist()])
        else:
            self._set_q(warm)
            before = lim.distances_of(data, idx)
            self._set_q(now)
        closer = after < before - CLOSER
        fingers = self._body_finger[lim.pair_bodies[idx[closer]].ravel()]
        close[fingers[fingers >= 0]] = True
        return close

    def _seed_order(self, stalled: np.ndarray) -> list[int]:
        """The order `_restart` tries `_seeds` in: first the seeds that last restored the
        ``stalled`` (F,) bool fingers (`_seed_won`, in finger order), then the rest as
        listed (a finger's target moves little between its stalls: the seed that got it out
        last time mostly does again)."""
        won = [int(k) for k in self._seed_won[stalled] if k >= 0]
        first = list(dict.fromkeys(won))
        return first + [k for k in range(len(self._seeds)) if k not in first]

    def _restart(self, stalled: np.ndarray, err: np.ndarray) -> tuple[str, ...]:
        """Re-solve the stalled fingers from the seeds `_seeds` (their joints only; the
        other fingers keep their solution), in `_seed_order`, and keep, finger by finger
        when no joint is shared between fingers (else for all at once, by the summed
        error), the result with the lowest tip error: the warm start unless a restart
        lowers it. The seeds stop at the first after which every stalled finger is within
        ``ik.stall_error`` (no longer stalled; the frames after refine it). Fingers that
        no restart improved remember their target (`RESTART_MOVE`) and wait
        (`RESTART_HOLD`); those it did, the seed that did (`_seed_won`)."""
        warm_q = self.configuration.q
        best_q, best_err = warm_q.copy(), err.copy()
        best_seed = np.full(len(err), -1, dtype=np.int64)
        mask = self._tip_chains[stalled].any(axis=0)
        for k in self._seed_order(stalled):
            if bool(np.all(best_err[stalled] <= self.config.ik.stall_error)):
                break
            self._set_q(np.where(mask, self._seeds[k], warm_q))
            try:
                err2, _ = self._iterate(self.config.ik.restart_iterations, teleop=False)
            except mink.NoSolutionFound:
                continue
            q2 = self.configuration.data.qpos
            if self._independent:
                better = stalled & (err2 < best_err - PROGRESS_TOLERANCE)
                for i in np.flatnonzero(better):
                    chain = self._tip_chains[i]
                    best_q[chain] = q2[chain]
                    best_err[i] = err2[i]
                    best_seed[i] = k
            elif float(err2.sum()) < float(best_err.sum()) - PROGRESS_TOLERANCE:
                best_q, best_err = q2.copy(), err2.copy()
                best_seed[stalled] = k
        self._cooldown = RESTART_COOLDOWN
        self._set_q(best_q)
        improved = best_err < err - PROGRESS_TOLERANCE
        self._failed[stalled & ~improved] = self._targets_world[stalled & ~improved]
        self._failed[improved] = np.nan
        self._hold[stalled & ~improved] = RESTART_HOLD
        self._seed_won[improved] = best_seed[improved]
        return ("restarted",) if improved.any() else ("stalled",)

    def _after_safety(self, q: np.ndarray) -> None:
        qi = self._q0_ik.copy()
        qi[self._ik_qadr] = q[self._ik_idx]
        if not np.array_equal(qi, self.configuration.q):
            self.configuration.update(qi)


__all__ = [
    "FingertipRetargeter",
    "QPBuffers",
    "body_fingers",
    "collision_limit",
    "dof_bounds",
    "palm_pose",
    "restart_seeds",
    "tip_chains",
]
