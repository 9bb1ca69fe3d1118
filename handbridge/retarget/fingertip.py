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

Where the fingers share no joint (``ik.finger_search``, every shipped hand), the same
problem without the collision rows separates into one small problem per finger, and
`handbridge.retarget.finger_search` solves those exactly, compiled, with a global search
over each finger's joint box in place of the stall restarts. Only the fingers that this
would bring closer than ``collision.min_distance`` to a guarded geom (and closer than they
were) take the QP iterations above, from the warm start, with the others in place.
Units: m, rad.
"""

from __future__ import annotations

import daqp
import mink
import mujoco
import numpy as np
from mink.limits.collision_avoidance_limit import compute_contact_normal_jacobian

from handbridge.errors import RetargetConfigError
from handbridge.jit import njit
from handbridge.retarget.config import CouplingSpec, RetargetConfig
from handbridge.retarget.finger_search import FingerSearch
from handbridge.retarget.retargeter import Retargeter
from handbridge.retarget.robot import RobotHand
from handbridge.retarget.safety import PairFilter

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

RESTART_MOVE = 0.01
"""[m] a finger whose restart found nothing better is not restarted again until its target
has moved this far from where it was then (an unreachable target stalls every frame)."""


@njit
def _pair_rows(
    fromto: np.ndarray,
    dist: np.ndarray,
    body1: np.ndarray,
    body2: np.ndarray,
    chain: np.ndarray,
    jnt_type: np.ndarray,
    jnt_dof: np.ndarray,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    out: np.ndarray,
) -> None:
    """mink's collision rows for hinge and slide joints, all pairs at once: for pair ``r``
    with nearest points ``fromto[r]`` (6,) [m] (on ``body1[r]``, then on ``body2[r]``),
    ``out[r]`` (nv,) = -sign(dist) * n . (J2 - J1), n the unit vector from the first point
    to the second ((1, 0, 0) when they coincide, as ``mju_normalize3``), J the point
    Jacobians from the joint axes ``xaxis`` and anchors ``xanchor`` (njnt, 3) of the
    joints ``chain`` (nbody, njnt) bool says move each body. ``out`` must be zeroed."""
    for r in range(fromto.shape[0]):
        n0 = fromto[r, 3] - fromto[r, 0]
        n1 = fromto[r, 4] - fromto[r, 1]
        n2 = fromto[r, 5] - fromto[r, 2]
        norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if norm < 1e-15:
            n0, n1, n2 = 1.0, 0.0, 0.0
        else:
            n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
        sign = -1.0 if dist[r] >= 0 else 1.0
        for j in range(chain.shape[1]):
            for side in range(2):
                body = body2[r] if side == 1 else body1[r]
                if not chain[body, j]:
                    continue
                a0, a1, a2 = xaxis[j, 0], xaxis[j, 1], xaxis[j, 2]
                if jnt_type[j] == 3:  # hinge: axis x (point - anchor)
                    p0 = fromto[r, 3 * side] - xanchor[j, 0]
                    p1 = fromto[r, 3 * side + 1] - xanchor[j, 1]
                    p2 = fromto[r, 3 * side + 2] - xanchor[j, 2]
                    v0 = a1 * p2 - a2 * p1
                    v1 = a2 * p0 - a0 * p2
                    v2 = a0 * p1 - a1 * p0
                else:  # slide: the axis
                    v0, v1, v2 = a0, a1, a2
                val = n0 * v0 + n1 * v1 + n2 * v2
                out[r, jnt_dof[j]] += sign * (val if side == 1 else -val)


@njit
def _site_jacobian(
    pos: np.ndarray,
    body: np.ndarray,
    chain: np.ndarray,
    jnt_type: np.ndarray,
    jnt_dof: np.ndarray,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    out: np.ndarray,
) -> None:
    """Point Jacobians of k points for hinge and slide joints: rows ``3 i .. 3 i + 2`` of
    ``out`` (3k, nv) [m/rad] are d pos[i] / dq for the point ``pos[i]`` (3,) [m] fixed on
    body ``body[i]``: axis x (point - anchor) for a hinge, the axis for a slide, over the
    joints ``chain`` (nbody, njnt) says move the body (the same as ``mj_jacSite``, from
    ``mj_kinematics`` alone). ``out`` must be zeroed."""
    for i in range(pos.shape[0]):
        b = body[i]
        for j in range(chain.shape[1]):
            if not chain[b, j]:
                continue
            a0, a1, a2 = xaxis[j, 0], xaxis[j, 1], xaxis[j, 2]
            if jnt_type[j] == 3:
                p0 = pos[i, 0] - xanchor[j, 0]
                p1 = pos[i, 1] - xanchor[j, 1]
                p2 = pos[i, 2] - xanchor[j, 2]
                out[3 * i, jnt_dof[j]] = a1 * p2 - a2 * p1
                out[3 * i + 1, jnt_dof[j]] = a2 * p0 - a0 * p2
                out[3 * i + 2, jnt_dof[j]] = a0 * p1 - a1 * p0
            else:
                out[3 * i, jnt_dof[j]] = a0
                out[3 * i + 1, jnt_dof[j]] = a1
                out[3 * i + 2, jnt_dof[j]] = a2


@njit
def _qp_terms(
    jac: np.ndarray,
    err: np.ndarray,
    delta: float,
    cost2: float,
    reg: float,
    posture2: float,
    q: np.ndarray,
    q0: np.ndarray,
    hess: np.ndarray,
    grad: np.ndarray,
) -> None:
    """Gauss-Newton terms of the tip and posture tasks: ``hess`` (nv, nv) =
    cost2 J' W J + reg I, ``grad`` (nv,) = cost2 J' W e + posture2 (q - q0), for tip
    errors ``err`` (3k,) [m] and Jacobian ``jac`` (3k, nv) [m/rad]. W weights each tip's
    three rows by min(1, delta / |e_i|) (the Huber loss of the tip distance, iteratively
    reweighted: quadratic within ``delta`` [m], linear beyond); ``delta <= 0``: W = I
    (least squares). ``reg`` is the posture cost squared plus the damping."""
    nv = q.shape[0]
    for a in range(nv):
        grad[a] = posture2 * (q[a] - q0[a])
        for b in range(nv):
            hess[a, b] = 0.0
        hess[a, a] = reg
    for i in range(err.shape[0] // 3):
        e0, e1, e2 = err[3 * i], err[3 * i + 1], err[3 * i + 2]
        w = cost2
        if delta > 0:
            dist = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if dist > delta:
                w = cost2 * delta / dist
        for r in range(3 * i, 3 * i + 3):
            er = w * err[r]
            for a in range(nv):
                ja = jac[r, a]
                if ja == 0.0:
                    continue
                grad[a] += ja * er
                wa = w * ja
                for b in range(a, nv):
                    hess[a, b] += wa * jac[r, b]
    for a in range(nv):
        for b in range(a + 1, nv):
            hess[b, a] = hess[a, b]


@njit
def _step_bounds(
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    gain: float,
    radius: float,
    bl: np.ndarray,
    bu: np.ndarray,
) -> None:
    """Box bounds of one IK step dq (nv,) [rad] into ``bl``, ``bu``: the joint limits
    ``lower``, ``upper`` approached at ``gain``, the trust region ``radius`` [rad] and the
    frame's box ``lo <= q + dq <= hi``; clamped so that dq = 0 (q itself) is feasible."""
    for a in range(q.shape[0]):
        low = max(max(gain * (lower[a] - q[a]), -radius), lo[a] - q[a])
        up = min(min(gain * (upper[a] - q[a]), radius), hi[a] - q[a])
        bl[a] = min(low, 0.0)
        bu[a] = max(up, 0.0)


def _joint_chain(model: mujoco.MjModel) -> np.ndarray:
    """(nbody, njnt) bool: the joints that move each body (its own and its ancestors')."""
    chain = np.zeros((model.nbody, model.njnt), dtype=np.bool_)
    for b in range(1, model.nbody):
        chain[b] = chain[model.body_parentid[b]]
        chain[b, model.body_jntadr[b] : model.body_jntadr[b] + model.body_jntnum[b]] = True
    return chain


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
    """mink's `CollisionAvoidanceLimit` with a tighter, compiled broad phase
    (`handbridge.retarget.safety.PairFilter`: bounding spheres, as mink's, and world-
    aligned bounding boxes from each geom's local AABB, ``model.geom_aabb``). Both tests
    are conservative, so no pair that could produce a constraint is dropped; the
    constraint is unchanged, the per-pair distance queries (the cost of an IK step on hands
    with many close boxes or meshes) are fewer. It extends mink 1.3's broad-phase hook
    (``_broadphase_survivors``); a test checks that the constraint equals mink's own.
    `active_rows` gives only the active rows (what the direct daqp path uses).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *args: object,
        allowed: np.ndarray | None = None,
        **kwargs: object,
    ) -> None:
        # allowed: (A, 2) geom id pairs that may collide (`RobotHand.collision_pairs`, by
        # MuJoCo's own filters); when given, it replaces mink's filters (which drop the
        # children of a palm welded to the world, pairs MuJoCo does collide).
        self._allowed = (
            None if allowed is None else {tuple(p) for p in np.asarray(allowed).tolist()}
        )
        super().__init__(model, *args, **kwargs)  # type: ignore[arg-type]
        pairs = np.array(self.geom_id_pairs, dtype=int).reshape(-1, 2)
        self._filter = PairFilter(model, pairs)
        self._bodies = model.geom_bodyid[pairs].astype(int)  # (P, 2)
        self._fromtos = np.zeros((len(pairs), 6))
        self._dists = np.zeros(len(pairs))
        self._active = np.zeros(len(pairs), dtype=np.int64)
        self._g1_list: list[int] = self._filter.g1.tolist()
        self._g2_list: list[int] = self._filter.g2.tolist()
        self._fromto_rows = list(self._fromtos)  # (6,) views, one per pair
        self._chain = _joint_chain(model)  # for the compiled rows
        self._jnt_type = model.jnt_type.astype(np.int64)
        self._jnt_dof = model.jnt_dofadr.astype(np.int64)
        hinge, slide = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE
        self._hinge_only = bool(np.all((model.jnt_type == hinge) | (model.jnt_type == slide)))

    def _construct_geom_id_pairs(self, geom_pairs: object) -> list[tuple[int, int]]:
        if self._allowed is None:
            return list(super()._construct_geom_id_pairs(geom_pairs))
        out = set()
        for group_a, group_b in self._collision_pairs_to_geom_id_pairs(geom_pairs):  # type: ignore[arg-type]
            for a in group_a:
                for b in group_b:
                    key = (min(a, b), max(a, b))
                    if key in self._allowed:
                        out.add(key)
        return sorted(out)

    def _broadphase_survivors(self, data: mujoco.MjData) -> np.ndarray:
        return self._filter.near(data, self.collision_detection_distance)

    def _distances(self, data: mujoco.MjData, pairs: np.ndarray | None = None) -> int:
        """Distances of the pairs within the detection distance at ``data``'s pose (only
        those ``pairs`` (P,) bool marks, when given), into ``_dists``, their nearest
        points into ``_fromtos`` and their indices into ``_active``; returns how many."""
        model = self.model
        distmax = self.collision_detection_distance
        near = self._broadphase_survivors(data)
        if pairs is not None:
            near = near[pairs[near]]
        # Python ints and preallocated row views: the per-pair Python work, not MuJoCo's
        # query, was most of this loop's cost.
        g1l, g2l, rows_ft, active = self._g1_list, self._g2_list, self._fromto_rows, self._active
        dist = self._dists
        geom_distance = mujoco.mj_geomDistance
        n = 0
        for idx in near.tolist():
            d = geom_distance(model, data, g1l[idx], g2l[idx], distmax, rows_ft[n])
            if abs(d - distmax) >= 1e-12:
                dist[n] = d
                active[n] = idx
                n += 1
        return n

    @property
    def pair_bodies(self) -> np.ndarray:
        """(P, 2) body ids of the guarded pairs, in `geom_id_pairs` order."""
        return np.asarray(self._bodies)

    def pairs_below(self, data: mujoco.MjData, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """The guarded pairs closer than ``distance`` [m] at ``data``'s pose (after
        ``mj_kinematics``): (r,) their indices, ascending, and (r,) [m] their distances."""
        near = self._filter.near(data, distance)
        dist = self.distances_of(data, near, distance)
        keep = dist < distance - 1e-12
        return near[keep], dist[keep]

    def distances_of(
        self, data: mujoco.MjData, pairs: np.ndarray, cap: float | None = None
    ) -> np.ndarray:
        """(r,) [m] distances of the guarded ``pairs`` (indices) at ``data``'s pose, capped
        at ``cap`` (default the detection distance)."""
        model, g1l, g2l, ft = self.model, self._g1_list, self._g2_list, self._fromtos[0]
        cap = self.collision_detection_distance if cap is None else cap
        geom_distance = mujoco.mj_geomDistance
        return np.array(
            [geom_distance(model, data, g1l[i], g2l[i], cap, ft) for i in pairs.tolist()],
            dtype=float,
        )

    def active_rows(
        self, data: mujoco.MjData, pairs: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The pairs within the detection distance at ``data``'s pose (after
        ``mj_kinematics`` and ``mj_comPos``; only those ``pairs`` (P,) bool marks, when
        given): (r, nv) rows ``G`` such that ``G @ dq`` is the rate at which each pair
        closes [m per unit dq], and (r,) their distances [m] (negative: penetrating).
        mink's constraint is ``G v <= gain * (d - d_min) / dt``."""
        model = self.model
        g1, g2 = self._filter.g1, self._filter.g2
        fromto, dist = self._fromtos, self._dists
        n = self._distances(data, pairs)
        act = self._active[:n]
        rows = np.zeros((n, model.nv))
        if self._hinge_only:
            _pair_rows(
                fromto[:n],
                dist[:n],
                self._bodies[act, 0],
                self._bodies[act, 1],
                self._chain,
                self._jnt_type,
                self._jnt_dof,
                data.xaxis,
                data.xanchor,
                rows,
            )
        else:  # mink's own per-pair Jacobians (ball or free joints)
            for r in range(n):
                row = compute_contact_normal_jacobian(
                    model,
                    data,
                    int(g1[act[r]]),
                    int(g2[act[r]]),
                    fromto[r],
                    self._normal,
                    self._jac1,
                    self._jac2,
                )
                rows[r] = -row if dist[r] >= 0 else row
        return rows, dist[:n].copy()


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
                allowed=self.ik_robot.collision_pairs(),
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
        self._failed = np.full((len(self._ik_sites), 3), np.nan)
        self._tip_chains = self._chains(self._ik_sites)
        lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
        mid = self._q0_ik.copy()
        limited = m.jnt_limited.astype(bool)
        mid[m.jnt_qposadr[limited]] = 0.5 * (lo + hi)[limited]
        self._mid_ik = mid
        # Restart seeds: the neutral pose, mid-range, and a quarter of the range from each
        # end (curled and open fingers, thumbs turned in and out).
        quarter = [self._q0_ik.copy(), self._q0_ik.copy()]
        for frac, qs in zip((0.25, 0.75), quarter, strict=True):
            qs[m.jnt_qposadr[limited]] = (lo + frac * (hi - lo))[limited]
        self._seeds = [self._q0_ik, mid, *quarter]
        # Fingers share no joint (a fixed palm): restarts may be kept finger by finger.
        self._independent = bool(np.all(self._tip_chains.sum(axis=0) <= 1))
        self._targets_world = np.zeros((len(self._ik_sites), 3))
        limited = m.jnt_limited.astype(bool)
        self._dof_lower = np.full(m.nv, -1e30)
        self._dof_upper = np.full(m.nv, 1e30)
        dof = m.jnt_dofadr[limited]
        self._dof_lower[dof] = m.jnt_range[limited, 0]
        self._dof_upper[dof] = m.jnt_range[limited, 1]
        self.configuration.update(self._q0_ik)
        # Compiled tip Jacobians (hinge and slide joints; else mj_jacSite) and reused QP
        # buffers: A rows for every guarded pair and coupling, bounds for nv more.
        self._chain = _joint_chain(m)
        self._jnt_type = m.jnt_type.astype(np.int64)
        self._jnt_dof = m.jnt_dofadr.astype(np.int64)
        hinge, slide = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE
        self._hinge_only = bool(np.all((m.jnt_type == hinge) | (m.jnt_type == slide)))
        self._need_com = not self._hinge_only or ik.solver != "daqp"  # mj_jac needs it
        self._site_body = m.site_bodyid[self._ik_sites].astype(np.int64)
        self._jac = np.zeros((3 * len(self._ik_sites), m.nv))
        self._hess = np.zeros((m.nv, m.nv))
        self._grad = np.zeros(m.nv)
        rows = sum(len(task.cost) for task in self.constraints)
        if self._collision_limit is not None:
            rows += len(self._collision_limit.geom_id_pairs)
        self._a_all = np.zeros((rows, m.nv))
        self._bu = np.zeros(m.nv + rows)
        self._bl = np.zeros(m.nv + rows)
        self._sense = np.zeros(m.nv + rows, dtype=np.intc)
        self._loss_delta = 0.0 if ik.tip_loss_delta is None else float(ik.tip_loss_delta)
        # The global search per finger (fingers sharing no joint; hinges only).
        self._search: FingerSearch | None = None
        if ik.finger_search and not FingerSearch.unsupported(m, self._tip_chains, config.couplings):
            self._search = FingerSearch(
                m, self._ik_sites, self._tip_chains, self._q0_ik, config.couplings
            )
        # The finger each body of the IK model belongs to (-1: the palm and the world).
        self._warm_distances: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # While set: (nv,) bool dofs the QP holds, (P,) bool guarded pairs it queries.
        self._qp_scope: tuple[np.ndarray, np.ndarray] | None = None
        body_joints = self._chain  # (nbody, njnt): the joints that move each body
        self._body_finger = np.full(m.nbody, -1, dtype=np.int64)
        for b in range(m.nbody):
            adrs = m.jnt_qposadr[body_joints[b]]
            hit = np.flatnonzero(self._tip_chains[:, adrs].any(axis=1))
            if len(hit):
                self._body_finger[b] = hit[0]
        self._pair_fingers = (
            np.zeros((0, 2), dtype=np.int64)
            if self._collision_limit is None
            else self._body_finger[self._collision_limit.pair_bodies]
        )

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
            self._failed.fill(np.nan)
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
            step = float(np.max(np.abs(dq)))
            progress = float(np.max(err - new_err))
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
        err = (d.site_xpos[self._ik_sites] - self._targets_world).reshape(-1)
        if self._hinge_only:
            jac = self._jac
            jac.fill(0.0)
            _site_jacobian(
                d.site_xpos[self._ik_sites],
                self._site_body,
                self._chain,
                self._jnt_type,
                self._jnt_dof,
                d.xaxis,
                d.xanchor,
                jac,
            )
        else:
            jac = self.tip_task.compute_jacobian(conf)  # (3k, nv)
        q = d.qpos  # hinge/slide joints only: qpos and dof indices coincide
        hess, grad = self._hess, self._grad
        _qp_terms(
            jac,
            err,
            self._loss_delta,
            ik.position_cost**2,
            ik.posture_cost**2 + ik.damping,
            ik.posture_cost**2,
            q,
            self._q0_ik,
            hess,
            grad,
        )
        bu, bl, sense, a_all = self._bu, self._bl, self._sense, self._a_all
        gain = self._conf_limit.gain
        # q itself is always feasible (a box may lag q): lower <= 0 <= upper.
        _step_bounds(q, self._dof_lower, self._dof_upper, lo, hi, gain, radius, bl, bu)
        pairs = None
        if self._qp_scope is not None:  # the other fingers hold still
            held, pairs = self._qp_scope
            bl[:nv][held] = 0.0
            bu[:nv][held] = 0.0
        m = 0
        if self._collision_limit is not None:
            g_rows, dist = self._collision_limit.active_rows(d, pairs)
            m = len(dist)
            if m:
                lim = self._collision_limit
                a_all[:m] = g_rows
                bu[nv : nv + m] = lim.gain * np.maximum(
                    dist - lim.minimum_distance_from_collisions, 0
                )
                bl[nv : nv + m] = -1e30
                sense[nv : nv + m] = 0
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
        flags = self._solve_fingers(world) if self._search is not None else self._qp_frame(world)
        q = self.neutral.copy()
        q[self._ik_idx] = conf.data.qpos[self._ik_qadr]
        return q, flags

    def _qp_frame(self, world: np.ndarray, fingers: np.ndarray | None = None) -> tuple[str, ...]:
        """The QP iterations of one frame from the current configuration, then, when some
        of the ``fingers`` (F,) bool (default all) stalled, their restart (`_restart`)."""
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
        stalled &= ~(moved <= RESTART_MOVE)
        if (
            stalled.any()
            and step < ik.stall_step
            and ik.restart_iterations > 0
            and self._cooldown == 0
        ):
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

    def _restart(self, stalled: np.ndarray, err: np.ndarray) -> tuple[str, ...]:
        """Re-solve the stalled fingers from each of `_seeds` (their joints only; the other
        fingers keep their solution) and keep, finger by finger when no joint is shared
        between fingers (else for all at once, by the summed error), the result with the
        lowest tip error: the warm start unless a restart lowers it. Fingers that no
        restart improved remember their target (`RESTART_MOVE`)."""
        warm_q = self.configuration.q
        best_q, best_err = warm_q.copy(), err.copy()
        mask = self._tip_chains[stalled].any(axis=0)
        for seed in self._seeds:
            self._set_q(np.where(mask, seed, warm_q))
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
            elif float(err2.sum()) < float(best_err.sum()) - PROGRESS_TOLERANCE:
                best_q, best_err = q2.copy(), err2
        self._cooldown = RESTART_COOLDOWN
        self._set_q(best_q)
        improved = best_err < err - PROGRESS_TOLERANCE
        self._failed[stalled & ~improved] = self._targets_world[stalled & ~improved]
        self._failed[improved] = np.nan
        return ("restarted",) if improved.any() else ("stalled",)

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
