"""Per-finger solve and global search for the fingertip retargeter.

When the fingers share no joint (the palm fixed in the IK model), each finger is a small
problem of its own: its 3 to 5 joints against one tip target. `FingerSearch` solves it per
frame, compiled, for every finger at once:

- the warm start is refined by a bounded Levenberg-Marquardt (tip position least squares
  plus the IK's posture regulariser, inside the joint limits) to the optimum of its basin;
- a target out of reach has several local minima of the tip error over a finger's joint
  box (a finger curled back against its limits, a thumb turned the other way), and a warm
  start can hold a finger in a poor one for many frames. So each finger's tip position is
  tabulated once over a grid of its joint box, and the entries nearest the target are
  refined too; a finger whose best basin beats its warm start's by a margin (a
  hysteresis against flipping) moves there (a restart);
- otherwise a finger stays in its basin and, with a speed limit, within the frame's
  reach of the warm start (the optimum inside that box).

Collisions are not part of this problem: the retargeter checks the result and hands the
fingers that come too close to its constrained QP. Kinematics are the product of
exponentials about the joint axes at ``qpos0`` (hinges only; tested against MuJoCo's).
Couplings inside a finger (``q[joint] = ratio * q[follows] + offset``) are kept by solving
over the finger's free joints only. Units: m, rad.
"""

from __future__ import annotations

import mujoco
import numpy as np

from handbridge.jit import njit, njit_inline
from handbridge.retarget.settings import CouplingSpec

GRID_SAMPLES = 1296
"""Table entries per finger (at most): a grid over the finger's free joints."""

NEAREST = 3
"""Table entries nearest the target refined per finger and frame (besides the warm start)."""

REFINE_ITERATIONS = 12
"""Levenberg-Marquardt iterations of one refinement (at most)."""

START_SLACK = 0.005
"""[m] for a target out of reach (the warm basin's error above `START_SLACK_FROM`), a
table entry that starts further than this beyond the basin's error is not refined: on
the real frames, none of those led to a better basin, and they were most of the cost."""

START_SLACK_FROM = 0.02
"""[m] see `START_SLACK`; nearer a reachable target the grid is too coarse to judge an
entry by its start."""

EXPLORE_ITERATIONS = 4
"""Iterations of the first look at a table entry (see `EXPLORE_SLACK`)."""

EXPLORE_SLACK = 0.01
"""[m] a table entry whose first look ends this much above what a move must beat is
dropped; the others are refined fully."""

REFINE_TOLERANCE = 1e-6
"""[m] a refinement ends once an iteration lowers its cost's root by less than this."""

UNLIMITED_RANGE = np.pi
"""[rad] half range searched for a hinge without limits."""

# Columns of the per-joint table `FingerSearch.kin`.
_AXIS, _ANCHOR, _QREF, _RATIO, _OFFSET, _Q0 = 0, 3, 6, 7, 8, 9
_KIN_COLUMNS = 10


@njit_inline
def _finger_tip(
    kin: np.ndarray,
    param: np.ndarray,
    p0: np.ndarray,
    n: int,
    z: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    work: np.ndarray,
) -> None:
    """Tip position ``pos`` (3,) [m] and its Jacobian ``jac`` (3, m) [m/rad] with respect
    to the finger's free joints ``z`` (m,) [rad], for a chain of ``n`` hinges (root first):
    joint k (row ``kin[k]``, see `FingerSearch`) turns by ``ratio * z[param[k]] + offset -
    qref`` about its axis through its anchor (world, at ``qpos0``); ``p0`` is the tip at
    ``qpos0``. Product of exponentials: p = T_0 T_1 ... T_{n-1} p0. ``work`` (n, 6) is
    scratch (each joint's axis and anchor at the pose)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    t0, t1, t2 = 0.0, 0.0, 0.0
    for k in range(n):
        u0, u1, u2 = kin[k, 0], kin[k, 1], kin[k, 2]
        c0, c1, c2 = kin[k, 3], kin[k, 4], kin[k, 5]
        # The joint's axis and anchor at the current pose.
        work[k, 0] = r00 * u0 + r01 * u1 + r02 * u2
        work[k, 1] = r10 * u0 + r11 * u1 + r12 * u2
        work[k, 2] = r20 * u0 + r21 * u1 + r22 * u2
        work[k, 3] = r00 * c0 + r01 * c1 + r02 * c2 + t0
        work[k, 4] = r10 * c0 + r11 * c1 + r12 * c2 + t1
        work[k, 5] = r20 * c0 + r21 * c1 + r22 * c2 + t2
        theta = kin[k, 7] * z[param[k]] + kin[k, 8] - kin[k, 6]
        s, c = np.sin(theta), np.cos(theta)
        v = 1.0 - c
        # Rodrigues: the rotation by theta about the unit axis u.
        k00, k01, k02 = c + u0 * u0 * v, u0 * u1 * v - u2 * s, u0 * u2 * v + u1 * s
        k10, k11, k12 = u1 * u0 * v + u2 * s, c + u1 * u1 * v, u1 * u2 * v - u0 * s
        k20, k21, k22 = u2 * u0 * v - u1 * s, u2 * u1 * v + u0 * s, c + u2 * u2 * v
        # x -> R (Rk (x - anchor) + anchor) + t
        d0 = c0 - (k00 * c0 + k01 * c1 + k02 * c2)
        d1 = c1 - (k10 * c0 + k11 * c1 + k12 * c2)
        d2 = c2 - (k20 * c0 + k21 * c1 + k22 * c2)
        t0 += r00 * d0 + r01 * d1 + r02 * d2
        t1 += r10 * d0 + r11 * d1 + r12 * d2
        t2 += r20 * d0 + r21 * d1 + r22 * d2
        r00, r01, r02 = (
            r00 * k00 + r01 * k10 + r02 * k20,
            r00 * k01 + r01 * k11 + r02 * k21,
            r00 * k02 + r01 * k12 + r02 * k22,
        )
        r10, r11, r12 = (
            r10 * k00 + r11 * k10 + r12 * k20,
            r10 * k01 + r11 * k11 + r12 * k21,
            r10 * k02 + r11 * k12 + r12 * k22,
        )
        r20, r21, r22 = (
            r20 * k00 + r21 * k10 + r22 * k20,
            r20 * k01 + r21 * k11 + r22 * k21,
            r20 * k02 + r21 * k12 + r22 * k22,
        )
    x, y, w = p0[0], p0[1], p0[2]
    pos[0] = r00 * x + r01 * y + r02 * w + t0
    pos[1] = r10 * x + r11 * y + r12 * w + t1
    pos[2] = r20 * x + r21 * y + r22 * w + t2
    for p in range(jac.shape[1]):
        jac[0, p] = 0.0
        jac[1, p] = 0.0
        jac[2, p] = 0.0
    for k in range(n):
        e0, e1, e2 = pos[0] - work[k, 3], pos[1] - work[k, 4], pos[2] - work[k, 5]
        a0, a1, a2 = work[k, 0], work[k, 1], work[k, 2]
        p = param[k]
        ratio = kin[k, 7]
        jac[0, p] += ratio * (a1 * e2 - a2 * e1)
        jac[1, p] += ratio * (a2 * e0 - a0 * e2)
        jac[2, p] += ratio * (a0 * e1 - a1 * e0)


@njit_inline
def _posture_cost(kin: np.ndarray, param: np.ndarray, n: int, z: np.ndarray) -> float:
    """Sum over the chain of (q_k - q0_k)^2 [rad^2] at free joints ``z``."""
    out = 0.0
    for k in range(n):
        d = kin[k, 7] * z[param[k]] + kin[k, 8] - kin[k, 9]
        out += d * d
    return out


@njit
def _refine(
    kin: np.ndarray,
    param: np.ndarray,
    p0: np.ndarray,
    n: int,
    lo: np.ndarray,
    hi: np.ndarray,
    target: np.ndarray,
    posture2: float,
    z: np.ndarray,
    iterations: int,
    scratch: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> float:
    """Minimise |tip(z) - target|^2 + posture2 |q(z) - q0|^2 over the box ``lo <= z <=
    hi`` from ``z`` (m,), in place: Levenberg-Marquardt steps on the free parameters (a
    parameter at a bound whose descent points outward is held), shortened to stay in the
    box (clipped into it when that leaves too little), kept only when they lower the
    cost. Returns the tip error [m] at the final ``z``. Scratch, so that nothing is
    allocated here (it runs many times a frame): ``scratch`` = (``vec`` (3, m), ``mat``
    (5, max(3, m), max(3, m + 1)), ``free`` (m,) bool, ``idx`` (m,) int, ``work`` (n, 6)).
    """
    vec, mat, free, idx, work = scratch
    m = z.shape[0]
    pos, pos_t = mat[0, 0, :3], mat[0, 1, :3]
    jac, jac_t = mat[1, :3, :m], mat[2, :3, :m]
    h, a = mat[3, :m, :m], mat[4, :m, : m + 1]
    trial, g, step, e = vec[0], vec[1], vec[2], mat[0, 2, :3]
    for p in range(m):  # start inside the box
        z[p] = min(max(z[p], lo[p]), hi[p])
    _finger_tip(kin, param, p0, n, z, pos, jac, work)
    e[0], e[1], e[2] = pos[0] - target[0], pos[1] - target[1], pos[2] - target[2]
    tip2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    cost = tip2 + posture2 * _posture_cost(kin, param, n, z)
    lam = 1e-3
    for _ in range(iterations):
        for p in range(m):
            g[p] = jac[0, p] * e[0] + jac[1, p] * e[1] + jac[2, p] * e[2]
            for q in range(m):
                h[p, q] = jac[0, p] * jac[0, q] + jac[1, p] * jac[1, q] + jac[2, p] * jac[2, q]
        for k in range(n):  # the posture rows, through the coupling map
            p = param[k]
            ratio = kin[k, 7]
            g[p] += posture2 * ratio * (ratio * z[p] + kin[k, 8] - kin[k, 9])
            h[p, p] += posture2 * ratio * ratio
        for p in range(m):
            free[p] = not (
                (z[p] <= lo[p] + 1e-12 and g[p] > 0) or (z[p] >= hi[p] - 1e-12 and g[p] < 0)
            )
        improved = False
        for _try in range(6):  # raise the damping until a step helps
            _damped_step(h, g, free, lam, a, idx, step)
            # Shorten the step to stay in the box (its direction descends); a step that
            # would barely move is clipped instead (the projection).
            alpha = 1.0
            for p in range(m):
                if z[p] + step[p] > hi[p]:
                    alpha = min(alpha, (hi[p] - z[p]) / step[p])
                elif z[p] + step[p] < lo[p]:
                    alpha = min(alpha, (lo[p] - z[p]) / step[p])
            if alpha < 0.1:
                alpha = 1.0
            for p in range(m):
                trial[p] = min(max(z[p] + alpha * step[p], lo[p]), hi[p])
            _finger_tip(kin, param, p0, n, trial, pos_t, jac_t, work)
            e0 = pos_t[0] - target[0]
            e1 = pos_t[1] - target[1]
            e2 = pos_t[2] - target[2]
            tip2_t = e0 * e0 + e1 * e1 + e2 * e2
            cost_t = tip2_t + posture2 * _posture_cost(kin, param, n, trial)
            if cost_t < cost:
                gain = np.sqrt(cost) - np.sqrt(cost_t)
                for p in range(m):
                    z[p] = trial[p]
                    for r in range(3):
                        jac[r, p] = jac_t[r, p]
                e[0], e[1], e[2] = e0, e1, e2
                cost, tip2 = cost_t, tip2_t
                lam = max(lam * 0.3, 1e-9)
                improved = gain > REFINE_TOLERANCE
                break
            lam *= 10.0
        if not improved:
            break
    return float(np.sqrt(tip2))


@njit_inline
def _damped_step(
    h: np.ndarray,
    g: np.ndarray,
    free: np.ndarray,
    lam: float,
    a: np.ndarray,
    idx: np.ndarray,
    out: np.ndarray,
) -> None:
    """Solve (H + lam diag(H) + lam 1e-6) s = -g over the ``free`` parameters into ``out``
    (the others get 0), by Gaussian elimination with partial pivoting (m is at most a
    handful); ``a`` (m, m + 1) and ``idx`` (m,) are scratch."""
    m = g.shape[0]
    k = 0
    for p in range(m):
        out[p] = 0.0
        if free[p]:
            idx[k] = p
            k += 1
    for i in range(k):
        for j in range(k):
            a[i, j] = h[idx[i], idx[j]]
        a[i, i] += lam * (h[idx[i], idx[i]] + 1e-6)
        a[i, k] = -g[idx[i]]
    for c in range(k):
        piv = c
        for i in range(c + 1, k):
            if abs(a[i, c]) > abs(a[piv, c]):
                piv = i
        if piv != c:
            for j in range(k + 1):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
        for i in range(c + 1, k):
            f = a[i, c] / a[c, c]
            for j in range(c, k + 1):
                a[i, j] -= f * a[c, j]
    for i in range(k - 1, -1, -1):
        v = a[i, k]
        for j in range(i + 1, k):
            v -= a[i, j] * out[idx[j]]
        out[idx[i]] = v / a[i, i]


@njit
def _tabulate(
    kin: np.ndarray, param: np.ndarray, p0: np.ndarray, n: int, samples: np.ndarray
) -> np.ndarray:
    """(S, 3) [m] tip positions of one finger at its free-joint ``samples`` (S, m)."""
    out = np.empty((samples.shape[0], 3))
    jac = np.empty((3, samples.shape[1]))
    work = np.empty((n, 6))
    for s in range(samples.shape[0]):
        _finger_tip(kin, param, p0, n, samples[s], out[s], jac, work)
    return out


@njit
def _solve_fingers(
    kin: np.ndarray,
    param: np.ndarray,
    p0: np.ndarray,
    n_joint: np.ndarray,
    n_param: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    table_z: np.ndarray,
    table_p: np.ndarray,
    table_start: np.ndarray,
    targets: np.ndarray,
    warm: np.ndarray,
    reach: np.ndarray,
    posture2: float,
    nearest: int,
    explore: np.ndarray,
    margin: float,
    fraction: float,
    out: np.ndarray,
    err: np.ndarray,
    moved: np.ndarray,
    jump: np.ndarray,
    jump_err: np.ndarray,
) -> None:
    """For each finger f (see the module docstring): refine the warm start ``warm[f]``
    (M,) inside the joint box ``lo[f]``, ``hi[f]`` to its basin's optimum, and, where
    ``explore[f]`` and that basin leaves more than ``margin`` to win, the ``nearest``
    table entries nearest ``targets[f]`` (3,) [m]; when the best of those beats
    the warm basin's tip error by ``max(margin, fraction * error)`` [m], it goes to
    ``out[f]`` (``moved[f]`` True); else the optimum within ``warm[f] +- reach[f]`` (M,)
    [rad] does. ``err[f]`` [m] receives the tip error at ``out[f]``; ``jump[f]`` the
    chosen basin's optimum, whatever the reach (``out[f]`` when that is within it), and
    ``jump_err[f]`` [m] its tip error."""
    mm = lo.shape[1]
    vec = np.empty((3, mm))
    mat = np.empty((5, max(3, mm), max(3, mm + 1)))
    free = np.empty(mm, dtype=np.bool_)
    idx = np.empty(mm, dtype=np.int64)
    work = np.empty((kin.shape[1], 6))
    z = np.empty(mm)
    box_lo = np.empty(mm)
    box_hi = np.empty(mm)
    for f in range(targets.shape[0]):
        m = n_param[f]
        nj = n_joint[f]
        kf, pf, p0f, tf = kin[f], param[f], p0[f], targets[f]
        lof, hif = lo[f, :m], hi[f, :m]
        zm = z[:m]
        scratch = (vec[:, :m], mat, free[:m], idx[:m], work)
        zm[:] = warm[f, :m]
        basin = _refine(kf, pf, p0f, nj, lof, hif, tf, posture2, zm, REFINE_ITERATIONS, scratch)
        best = basin
        out[f, :m] = zm
        moved[f] = False
        inside = True
        for p in range(m):
            if abs(zm[p] - warm[f, p]) > reach[f, p]:
                inside = False
        # The table entries nearest the target, by insertion into a short sorted list.
        k = min(nearest, table_start[f + 1] - table_start[f])
        if not explore[f] or basin <= margin:
            k = 0
        near = np.full(max(k, 1), -1, dtype=np.int64)
        near_d = np.full(max(k, 1), np.inf)
        for s in range(table_start[f], table_start[f + 1] if k > 0 else table_start[f]):
            d0 = table_p[s, 0] - tf[0]
            d1 = table_p[s, 1] - tf[1]
            d2 = table_p[s, 2] - tf[2]
            d = d0 * d0 + d1 * d1 + d2 * d2
            if d >= near_d[k - 1]:
                continue
            i = k - 1
            while i > 0 and near_d[i - 1] > d:
                near_d[i] = near_d[i - 1]
                near[i] = near[i - 1]
                i -= 1
            near_d[i] = d
            near[i] = s
        bar = basin - max(margin, fraction * basin)  # what a move must beat
        for i in range(k):
            if basin > START_SLACK_FROM and np.sqrt(near_d[i]) > basin + START_SLACK:
                break  # this entry, and the later ones, start far worse than the basin
            zm[:] = table_z[near[i], :m]
            # A short look first: most entries lead nowhere better; the promising ones
            # are refined to the end.
            e = _refine(kf, pf, p0f, nj, lof, hif, tf, posture2, zm, EXPLORE_ITERATIONS, scratch)
            if e >= bar + EXPLORE_SLACK:
                continue
            e = _refine(kf, pf, p0f, nj, lof, hif, tf, posture2, zm, REFINE_ITERATIONS, scratch)
            if e < best:
                best = e
                if e < bar:
                    out[f, :m] = zm
                    moved[f] = True
        jump[f, :m] = out[f, :m]
        jump_err[f] = best if moved[f] else basin
        if moved[f]:
            err[f] = best
        elif inside:
            err[f] = basin
        else:  # the basin's optimum is beyond this frame's reach: the best within it
            for p in range(m):
                box_lo[p] = max(lof[p], warm[f, p] - reach[f, p])
                box_hi[p] = min(hif[p], warm[f, p] + reach[f, p])
                zm[p] = out[f, p]
            err[f] = _refine(
                kf,
                pf,
                p0f,
                nj,
                box_lo[:m],
                box_hi[:m],
                tf,
                posture2,
                zm,
                REFINE_ITERATIONS,
                scratch,
            )
            out[f, :m] = zm


class FingerSearch:
    """Each finger's kinematics and tip table, for `solve` (see the module docstring).

    Args:
        model: The IK model (a fixed palm; hinge joints only).
        sites: (F,) site ids of the fingertips, one per finger.
        chains: (F, nq) bool, the qpos entries that move each site; fingers share none.
        q0: (nq,) [rad] the posture target (the neutral pose).
        couplings: Couplings to keep, by joint name (``joint`` follows ``follows`` of the
            same finger, which follows none).
        samples: Table entries per finger (at most).

    Raises:
        ValueError: The model does not fit (`unsupported` says why beforehand).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        sites: np.ndarray,
        chains: np.ndarray,
        q0: np.ndarray,
        couplings: tuple[CouplingSpec, ...] = (),
        samples: int = GRID_SAMPLES,
    ) -> None:
        reason = self.unsupported(model, chains, couplings)
        if reason:
            raise ValueError(reason)
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)  # at qpos0
        follows = {
            int(model.jnt_qposadr[model.joint(c.joint).id]): (
                int(model.jnt_qposadr[model.joint(c.follows).id]),
                float(c.ratio),
                float(c.offset),
            )
            for c in couplings
        }
        adr_joint = {int(model.jnt_qposadr[j]): j for j in range(model.njnt)}
        nf = len(sites)
        adrs = [np.flatnonzero(chains[f]) for f in range(nf)]  # root first (MuJoCo order)
        n_max = max(len(a) for a in adrs)
        self.n_joint = np.array([len(a) for a in adrs], dtype=np.int64)
        self.kin = np.zeros((nf, n_max, _KIN_COLUMNS))
        self.kin[:, :, _RATIO] = 1.0
        self.param = np.zeros((nf, n_max), dtype=np.int64)
        self.p0 = np.array([data.site_xpos[s] for s in sites], dtype=float).reshape(nf, 3)
        self.qpos_adr = np.full((nf, n_max), -1, dtype=np.int64)  # joint k of finger f
        free_adr: list[list[int]] = []
        for f, chain in enumerate(adrs):
            free = [int(a) for a in chain if int(a) not in follows]
            free_adr.append(free)
            for k, adr in enumerate(chain.tolist()):
                j = adr_joint[adr]
                row = self.kin[f, k]
                row[_AXIS : _AXIS + 3] = data.xaxis[j]
                row[_ANCHOR : _ANCHOR + 3] = data.xanchor[j]
                row[_QREF] = model.qpos0[adr]
                row[_Q0] = q0[adr]
                self.qpos_adr[f, k] = adr
                if adr in follows:
                    leader, row[_RATIO], row[_OFFSET] = follows[adr]
                    self.param[f, k] = free.index(leader)
                else:
                    self.param[f, k] = free.index(adr)
        m_max = max(len(fr) for fr in free_adr)
        self.n_param = np.array([len(fr) for fr in free_adr], dtype=np.int64)
        self.free_adr = np.full((nf, m_max), -1, dtype=np.int64)
        self.lo = np.zeros((nf, m_max))
        self.hi = np.zeros((nf, m_max))
        self._speed = np.ones((nf, m_max))  # joint speed per unit parameter speed (max)
        for f in range(nf):
            self.free_adr[f, : len(free_adr[f])] = free_adr[f]
            lo = np.full(m_max, -np.inf)
            hi = np.full(m_max, np.inf)
            for k in range(int(self.n_joint[f])):
                j = adr_joint[int(self.qpos_adr[f, k])]
                qref = self.kin[f, k, _QREF]
                if model.jnt_limited[j]:
                    jl, jh = model.jnt_range[j]
                else:
                    jl, jh = qref - UNLIMITED_RANGE, qref + UNLIMITED_RANGE
                r, o = self.kin[f, k, _RATIO], self.kin[f, k, _OFFSET]
                zl, zh = sorted(((jl - o) / r, (jh - o) / r))
                p = int(self.param[f, k])
                lo[p], hi[p] = max(lo[p], zl), min(hi[p], zh)
                self._speed[f, p] = max(self._speed[f, p], abs(r))
            m = int(self.n_param[f])
            self.lo[f, :m], self.hi[f, :m] = lo[:m], np.maximum(hi[:m], lo[:m])
        self._build_tables(samples)
        # Every chain joint, flat: finger, parameter, qpos address, ratio, offset (`write`).
        valid = self.qpos_adr >= 0
        f_of, _ = np.nonzero(valid)
        self._joint_map = (
            f_of,
            self.param[valid],
            self.qpos_adr[valid],
            self.kin[:, :, _RATIO][valid],
            self.kin[:, :, _OFFSET][valid],
        )
        self._free_mask = self.free_adr >= 0
        self._free_index = np.maximum(self.free_adr, 0)
        self._reach = (np.inf, np.full((nf, m_max), np.inf))
        self._out = np.zeros((nf, m_max))
        self._err = np.zeros(nf)
        self._moved = np.zeros(nf, dtype=bool)
        self._jump = np.zeros((nf, m_max))
        self._jump_err = np.zeros(nf)
        self._all = np.ones(nf, dtype=np.bool_)

    @staticmethod
    def unsupported(
        model: mujoco.MjModel, chains: np.ndarray, couplings: tuple[CouplingSpec, ...] = ()
    ) -> str:
        """Why no search can be built for this IK model ('' when one can)."""
        if not np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE):
            return "the finger search needs hinge joints only"
        if chains.size == 0 or np.any(chains.sum(axis=0) > 1) or not np.all(chains.any(axis=1)):
            return "the finger search needs fingers that share no joint"
        finger_of = {int(a): f for f, row in enumerate(chains) for a in np.flatnonzero(row)}
        coupled = set()
        for c in couplings:
            a = int(model.jnt_qposadr[model.joint(c.joint).id])
            b = int(model.jnt_qposadr[model.joint(c.follows).id])
            coupled.add(a)
            if finger_of.get(a) is None or finger_of.get(a) != finger_of.get(b):
                return f"coupling {c.joint} -> {c.follows} is not inside one finger"
        for c in couplings:
            if int(model.jnt_qposadr[model.joint(c.follows).id]) in coupled:
                return f"coupling {c.joint} follows a coupled joint ({c.follows})"
        return ""

    def _build_tables(self, samples: int) -> None:
        zs, ps, starts = [], [], [0]
        for f in range(len(self.p0)):
            m = int(self.n_param[f])
            per = max(2, int(np.floor(samples ** (1.0 / m) + 1e-9)))
            axes = [np.linspace(self.lo[f, p], self.hi[f, p], per) for p in range(m)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, m)
            padded = np.zeros((len(grid), self.lo.shape[1]))
            padded[:, :m] = grid
            zs.append(padded)
            ps.append(self._tips_at(f, grid))
            starts.append(starts[-1] + len(grid))
        self.table_z = np.ascontiguousarray(np.concatenate(zs))
        self.table_p = np.ascontiguousarray(np.concatenate(ps))
        self.table_start = np.array(starts, dtype=np.int64)

    def _tips_at(self, f: int, z: np.ndarray) -> np.ndarray:
        grid = np.ascontiguousarray(z, dtype=float)
        return np.asarray(
            _tabulate(self.kin[f], self.param[f], self.p0[f], int(self.n_joint[f]), grid)
        )

    def tips(self, qpos: np.ndarray) -> np.ndarray:
        """(F, 3) [m] the fingertips at ``qpos`` (world frame), from this kinematics."""
        z = self.params(qpos)
        return np.array(
            [self._tips_at(f, z[f : f + 1, : self.n_param[f]])[0] for f in range(len(z))]
        )

    def params(self, qpos: np.ndarray) -> np.ndarray:
        """(F, M) [rad] each finger's free joints at ``qpos`` (padded with 0)."""
        z = np.asarray(qpos)[self._free_index]
        z[~self._free_mask] = 0.0
        return np.asarray(z)

    def write(self, z: np.ndarray, qpos: np.ndarray, fingers: np.ndarray | None = None) -> None:
        """Set the joints of the ``fingers`` (F,) bool (default all) in ``qpos`` from their
        parameters ``z`` (F, M), couplings included."""
        f, p, adr, ratio, offset = self._joint_map
        if fingers is not None:
            keep = np.asarray(fingers, dtype=bool)[f]
            f, p, adr, ratio, offset = f[keep], p[keep], adr[keep], ratio[keep], offset[keep]
        qpos[adr] = ratio * z[f, p] + offset

    def solve(
        self,
        qpos: np.ndarray,
        targets: np.ndarray,
        reach: float = np.inf,
        posture_cost: float = 0.0,
        nearest: int = NEAREST,
        explore: np.ndarray | None = None,
        margin: float = 0.002,
        fraction: float = 0.05,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per finger, from the warm start ``qpos``, for world-frame ``targets`` (F, 3) [m]
        (see `_solve_fingers`): (F, M) parameters (`write` puts them into a qpos), (F,)
        their tip errors [m], (F,) bool the fingers moved to another basin, (F, M) the
        optimum of the chosen basin beyond this frame's reach and (F,) its tip errors [m]. ``reach``
        [rad]: how far a joint may move this frame within its basin; ``posture_cost``
        [1/rad]: the regulariser toward ``q0``; ``explore`` (F,) bool: the fingers whose
        other basins are searched (default all); ``margin`` [m], ``fraction``: the
        hysteresis of a move. The arrays are reused by the next call."""
        warm = self.params(qpos)
        if self._reach[0] != reach:  # joint speed to parameter speed, once per value
            self._reach = (reach, np.ascontiguousarray(reach / self._speed))
        _solve_fingers(
            self.kin,
            self.param,
            self.p0,
            self.n_joint,
            self.n_param,
            self.lo,
            self.hi,
            self.table_z,
            self.table_p,
            self.table_start,
            np.ascontiguousarray(targets, dtype=float),
            warm,
            self._reach[1],
            float(posture_cost) ** 2,
            int(nearest),
            self._all if explore is None else np.asarray(explore, dtype=np.bool_),
            float(margin),
            float(fraction),
            self._out,
            self._err,
            self._moved,
            self._jump,
            self._jump_err,
        )
        return self._out, self._err, self._moved, self._jump, self._jump_err


__all__ = ["FingerSearch"]
