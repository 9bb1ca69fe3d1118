"""Compiled kernels of the fingertip IK's QP step (hinge and slide joints).

What `handbridge.retarget.fingertip.FingertipRetargeter` assembles daqp's problem from,
one IK step at a time: the tip points' Jacobians (`site_jacobian`), the Gauss-Newton
terms of the tip and posture tasks (`qp_terms`), the step's box bounds (`step_bounds`)
and the collision rows of the guarded pairs (`pair_rows`, used by
`handbridge.retarget.collision_limit`). They read the joint layout from `JointLayout`.
Units: m, rad.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from handbridge.jit import njit, njit_inline


class JointLayout(NamedTuple):
    """The joints of a MuJoCo model as the compiled kernels read them."""

    chain: np.ndarray
    """(nbody, njnt) bool: the joints that move each body (its own and its ancestors')."""
    jnt_type: np.ndarray
    """(njnt,) int64 ``mjtJoint`` of each joint (3: hinge, 2: slide)."""
    jnt_dof: np.ndarray
    """(njnt,) int64 first dof of each joint."""
    hinge_only: bool
    """Every joint is a hinge or a slide (the kernels handle no others)."""

    @classmethod
    def of(cls, model: mujoco.MjModel) -> JointLayout:
        """The layout of ``model``."""
        chain = np.zeros((model.nbody, model.njnt), dtype=np.bool_)
        for b in range(1, model.nbody):
            chain[b] = chain[model.body_parentid[b]]
            chain[b, model.body_jntadr[b] : model.body_jntadr[b] + model.body_jntnum[b]] = True
        hinge, slide = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE
        return cls(
            chain=chain,
            jnt_type=model.jnt_type.astype(np.int64),
            jnt_dof=model.jnt_dofadr.astype(np.int64),
            hinge_only=bool(np.all((model.jnt_type == hinge) | (model.jnt_type == slide))),
        )


@njit_inline
def point_velocity(
    jnt_type: np.ndarray,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    j: int,
    x: float,
    y: float,
    z: float,
) -> tuple[float, float, float]:
    """Velocity [m/rad] (or [m/m]) of the point (x, y, z) [m] per unit motion of joint
    ``j``: axis x (point - anchor) for a hinge (``jnt_type`` 3), the axis for a slide."""
    a0, a1, a2 = xaxis[j, 0], xaxis[j, 1], xaxis[j, 2]
    if jnt_type[j] == 3:
        p0 = x - xanchor[j, 0]
        p1 = y - xanchor[j, 1]
        p2 = z - xanchor[j, 2]
        return a1 * p2 - a2 * p1, a2 * p0 - a0 * p2, a0 * p1 - a1 * p0
    return a0, a1, a2


@njit
def pair_rows(
    fromto: np.ndarray,
    dist: np.ndarray,
    active: np.ndarray,
    bodies: np.ndarray,
    joints: JointLayout,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    out: np.ndarray,
) -> None:
    """mink's collision rows for hinge and slide joints, all pairs at once: for row ``r``,
    the guarded pair ``active[r]`` with nearest points ``fromto[r]`` (6,) [m] (on
    ``bodies[active[r], 0]``, then on ``bodies[active[r], 1]``; ``bodies`` (P, 2)),
    ``out[r]`` (nv,) = -sign(dist) * n . (J2 - J1), n the unit vector from the first point
    to the second ((1, 0, 0) when they coincide, as ``mju_normalize3``), J the point
    Jacobians from the joint axes ``xaxis`` and anchors ``xanchor`` (njnt, 3) of the
    joints that move each body (``joints.chain``). Writes rows 0 .. len(active) - 1 of
    ``out`` (zeroed here)."""
    chain, jnt_type, jnt_dof = joints.chain, joints.jnt_type, joints.jnt_dof
    for r in range(active.shape[0]):
        out[r].fill(0.0)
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
                body = bodies[active[r], side]
                if not chain[body, j]:
                    continue
                k = 3 * side
                v0, v1, v2 = point_velocity(
                    jnt_type, xaxis, xanchor, j, fromto[r, k], fromto[r, k + 1], fromto[r, k + 2]
                )
                val = n0 * v0 + n1 * v1 + n2 * v2
                out[r, jnt_dof[j]] += sign * (val if side == 1 else -val)


@njit
def site_jacobian(
    pos: np.ndarray,
    body: np.ndarray,
    joints: JointLayout,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    out: np.ndarray,
) -> None:
    """Point Jacobians of k points for hinge and slide joints: rows ``3 i .. 3 i + 2`` of
    ``out`` (3k, nv) [m/rad] are d pos[i] / dq for the point ``pos[i]`` (3,) [m] fixed on
    body ``body[i]``: axis x (point - anchor) for a hinge, the axis for a slide, over the
    joints that move the body (``joints.chain``; the same as ``mj_jacSite``, from
    ``mj_kinematics`` alone). ``out`` must be zeroed."""
    chain, jnt_type, jnt_dof = joints.chain, joints.jnt_type, joints.jnt_dof
    for i in range(pos.shape[0]):
        b = body[i]
        for j in range(chain.shape[1]):
            if not chain[b, j]:
                continue
            v0, v1, v2 = point_velocity(
                jnt_type, xaxis, xanchor, j, pos[i, 0], pos[i, 1], pos[i, 2]
            )
            out[3 * i, jnt_dof[j]] = v0
            out[3 * i + 1, jnt_dof[j]] = v1
            out[3 * i + 2, jnt_dof[j]] = v2


@njit
def qp_terms(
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
def step_bounds(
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


class QPWeights(NamedTuple):
    """The fixed scalars of the fingertip IK's QP (one retargeter's settings)."""

    delta: float
    """[m] Huber width of the tip loss (``<= 0``: least squares), see `qp_terms`."""
    cost2: float
    """[1/m^2] the tip position cost squared."""
    reg: float
    """[1/rad^2] the posture cost squared plus the damping (the Hessian's diagonal)."""
    posture2: float
    """[1/rad^2] the posture cost squared."""
    gain: float
    """The joint limits' approach gain (`mink.ConfigurationLimit`), see `step_bounds`."""


class QPState(NamedTuple):
    """What one IK step's QP is linearised at, from the IK model's ``MjData``."""

    site_xpos: np.ndarray
    """(nsite, 3) [m] site positions (after ``mj_kinematics``)."""
    xaxis: np.ndarray
    """(njnt, 3) joint axes in the world frame."""
    xanchor: np.ndarray
    """(njnt, 3) [m] joint anchors in the world frame."""
    q: np.ndarray
    """(nv,) [rad] joint values (hinge and slide joints: qpos and dofs coincide)."""


@njit
def qp_problem(
    state: QPState,
    sites: np.ndarray,
    site_body: np.ndarray,
    targets: np.ndarray,
    joints: JointLayout,
    q0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    held: np.ndarray,
    weights: QPWeights,
    radius: float,
    tips: np.ndarray,
    err: np.ndarray,
    jac: np.ndarray,
    hess: np.ndarray,
    grad: np.ndarray,
    bl: np.ndarray,
    bu: np.ndarray,
) -> None:
    """One IK step's QP terms and box bounds in one call (hinge and slide joints): the tip
    points ``tips`` (k, 3) [m] of the sites ``sites`` (k,) (on bodies ``site_body``), their
    errors ``err`` (3k,) [m] to ``targets`` (k, 3) [m], the Jacobian ``jac`` (3k, nv)
    (`site_jacobian`), ``hess`` and ``grad`` (`qp_terms`, posture towards ``q0``), and
    ``bl``, ``bu`` (the first nv entries: `step_bounds`, then zero for the ``held`` (nv,)
    bool dofs)."""
    xpos = state.site_xpos
    for i in range(sites.shape[0]):
        for c in range(3):
            tips[i, c] = xpos[sites[i], c]
            err[3 * i + c] = tips[i, c] - targets[i, c]
    jac.fill(0.0)
    site_jacobian(tips, site_body, joints, state.xaxis, state.xanchor, jac)
    w = weights
    qp_terms(jac, err, w.delta, w.cost2, w.reg, w.posture2, state.q, q0, hess, grad)
    step_bounds(state.q, lower, upper, lo, hi, w.gain, radius, bl, bu)
    for a in range(held.shape[0]):
        if held[a]:
            bl[a] = 0.0
            bu[a] = 0.0


@njit
def row_bounds(
    dist: np.ndarray,
    gain: float,
    minimum: float,
    nv: int,
    bl: np.ndarray,
    bu: np.ndarray,
    sense: np.ndarray,
) -> None:
    """Bounds of the collision rows after the first ``nv`` (box) entries: row r closes by
    at most ``gain * max(dist[r] - minimum, 0)`` [m] (``dist`` (r,) [m]), no lower bound
    (-1e30), an inequality (daqp's sense 0)."""
    for r in range(dist.shape[0]):
        bu[nv + r] = gain * max(dist[r] - minimum, 0.0)
        bl[nv + r] = -1e30
        sense[nv + r] = 0


__all__ = [
    "JointLayout",
    "QPState",
    "QPWeights",
    "pair_rows",
    "qp_problem",
    "qp_terms",
    "row_bounds",
    "site_jacobian",
    "step_bounds",
]
