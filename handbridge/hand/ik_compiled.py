"""The single-hand IK: `solve_hand`, the closed form of `handbridge.hand.ik` compiled.

For one hand, numpy's per-call overhead (~1 us per operation on tiny arrays) dominates
the batched `handbridge.hand.ik.solve_fingers`; `solve_hand` is the same algorithm on
scalars, compiled with numba (`handbridge.jit`), and `solve_hands` loops it over hands.
The tests check that both paths agree to 1e-11 rad. Frames, equations and clamping are
those of `handbridge.hand.ik`.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from handbridge.hand.ik import (
    _NEWTON_MAX_ITER,
    _NEWTON_STEP_TOL,
    _STRAIGHT_ULPS,
    _TWO_PI,
    CLAMP_TOLERANCE,
    coupling_method,
    reach_rhs,
)
from handbridge.hand.pose import is_rigid
from handbridge.jit import njit

# --- the single-hand path: the same solution, compiled, one hand per call ----------------
#
# For one hand, numpy's per-call overhead (~1 us per operation on tiny arrays) dominates
# the batch path; `solve_hand` is the same algorithm on scalars, compiled with numba
# (tests check that both agree to 1e-11 rad). Everything that depends on the model only
# sits in one (5, TABLE_COLUMNS) float table per model (`finger_table`), one row per
# finger, so a call passes a handful of arrays and no Python objects.

# Columns of the finger table.
_A: Final = 0
_B: Final = 1
_C: Final = 2
_K: Final = 3
_METHOD: Final = 4  # index into _METHODS
_ABD_LO: Final = 5
_ABD_HI: Final = 6
_FLEX_LO: Final = 7
_FLEX_HI: Final = 8
_PIP_LO: Final = 9
_PIP_HI: Final = 10
_M_LO: Final = 11  # range of |B|
_M_HI: Final = 12
_F_LO: Final = 13  # eq. 4.11's right side at m_lo and m_hi
_F_HI: Final = 14
_SUM_SQ: Final = 15  # a^2 + b^2 + c^2
_AXIS_EPS: Final = 16  # below this distance [m] from the abduction axis a tip is on it
_STRAIGHT_TOL: Final = 17  # rounding level of the straight finger's reach
_QUINTIC: Final = 18  # c5, c3, c2, c1 of the quintic, then the sum of their magnitudes
_BASE: Final = 23  # the finger base [m] in the right-hand frame (3)
_ROT: Final = 26  # finger_base_to_hand, row-major (9)
_TABLE_SIZE: Final = 33
_TABLE_P: Final = 35  # quintic start table: the rhs-free part P(x) at 33 x ...
_TABLE_X: Final = _TABLE_P + _TABLE_SIZE  # ... and those x (increasing)
TABLE_COLUMNS: Final = _TABLE_X + _TABLE_SIZE
"""Number of columns of a `finger_table`."""

_METHODS: Final = ("quadratic", "cubic", "quintic", "numeric")

SOLVE_OK: Final = 0
"""`solve_hand` status: solved."""
SOLVE_BAD_PALM: Final = 1
"""`solve_hand` status: the palm pose is not a rigid transform (see `is_rigid`)."""
SOLVE_BAD_POINTS: Final = 2
"""`solve_hand` status: a point is not finite."""

USE_PREVIOUS: Final = 1
"""`solve_hand` flag: pick among equivalent roots the one nearest the previous angles."""
LEFT_HAND: Final = 2
"""`solve_hand` flag: the hand is a left one (the mirror of the right)."""
FINGER_PLANE: Final = 4
"""`solve_hand` flag: abduction from the finger's best-fit plane (see `solve_fingers`)."""


def finger_table(links: ArrayLike, couplings: ArrayLike, limits: ArrayLike,
                 base_positions: ArrayLike, rotations: ArrayLike) -> np.ndarray:  # fmt: skip
    """The constants `solve_hand` needs, one row per finger.

    Args:
        links: (5, 3) link lengths a, b, c [m].
        couplings: (5,) K per finger.
        limits: (5, 4, 2) lower/upper limits [rad] of abd, A, B, C.
        base_positions: (5, 3) finger bases [m] in the right-hand frame.
        rotations: (5, 3, 3) ``finger_base_to_hand`` (columns x_f, y_f, z_f).

    Returns:
        (5, `TABLE_COLUMNS`) float64. Writable, though nothing writes it: numba's
        dispatcher takes a slow path (~1 us) for a read-only argument.
    """
    ln = np.asarray(links, dtype=np.float64)
    ks = np.asarray(couplings, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    bases = np.asarray(base_positions, dtype=np.float64)
    rots = np.asarray(rotations, dtype=np.float64)
    out = np.zeros((ln.shape[0], TABLE_COLUMNS))
    for f in range(ln.shape[0]):
        a, b, c = (float(v) for v in ln[f])
        k = float(ks[f])
        b_lo, b_hi = float(lim[f, 2, 0]), float(lim[f, 2, 1])
        m_lo = 0.0 if (b_lo < 0.0 < b_hi) else min(abs(b_lo), abs(b_hi))
        m_hi = max(abs(b_lo), abs(b_hi))
        c5, c3, c2, c1 = 16 * a * c, 4 * a * b - 20 * a * c, 2 * b * c, 5 * a * c - 3 * a * b
        row = out[f]
        row[_A:_METHOD] = a, b, c, k
        row[_METHOD] = _METHODS.index(coupling_method(k))
        row[_ABD_LO:_PIP_LO] = lim[f, 0, 0], lim[f, 0, 1], lim[f, 1, 0], lim[f, 1, 1]
        row[_PIP_LO:_F_LO] = b_lo, b_hi, m_lo, m_hi
        row[_F_LO] = float(reach_rhs(m_lo, a, b, c, k))
        row[_F_HI] = float(reach_rhs(m_hi, a, b, c, k))
        row[_SUM_SQ] = a * a + b * b + c * c
        row[_AXIS_EPS] = 1e-12 * (a + b + c)
        row[_STRAIGHT_TOL] = _STRAIGHT_ULPS * float(np.finfo(float).eps) * (a * b + a * c + b * c)
        row[_QUINTIC : _QUINTIC + 5] = c5, c3, c2, c1, abs(c5) + abs(c3) + abs(c2) + abs(c1)
        row[_BASE : _BASE + 3] = bases[f]
        row[_ROT : _ROT + 9] = rots[f].ravel()
        # Start table for the quintic: P(x) at 33 x across the bracket (increasing), so a
        # lookup + linear interpolation starts Newton ~1e-5 away from the root.
        xs = np.linspace(math.cos(m_hi / 3.0), math.cos(m_lo / 3.0), _TABLE_SIZE)
        row[_TABLE_P:_TABLE_X] = ((c5 * xs**2 + c3) * xs + c2) * xs**2 + c1 * xs
        row[_TABLE_X:TABLE_COLUMNS] = xs
    return out


@njit
def _sinc(u: float) -> float:
    """sin(u) / u, finite at 0."""
    return 1.0 - u * u / 6.0 if abs(u) < 1e-4 else math.sin(u) / u


@njit
def _dg_dt(beta: float, a: float, b: float, c: float, k: float) -> float:
    """d/dt of eq. 4.11's right side in ``t = B^2`` [m^2 / rad^2] (see `_polish`)."""
    kk = 1.0 + k
    return -0.5 * (a * c * kk * kk * _sinc(kk * beta) + a * b * _sinc(beta)
                   + b * c * k * k * _sinc(k * beta))  # fmt: skip


@njit
def _numeric_g(t: float, rhs: float, a: float, b: float, c: float, k: float) -> tuple[
    float, float
]:  # fmt: skip
    """The increasing function of ``t = B^2`` whose root the numeric method finds, and its slope."""
    bt = math.sqrt(max(t, 0.0))
    f = a * c * math.cos((1.0 + k) * bt) + a * b * math.cos(bt) + b * c * math.cos(k * bt)
    return rhs - f, -_dg_dt(bt, a, b, c, k)


@njit
def _pip_numeric(rhs: float, a: float, b: float, c: float, k: float, lo: float,
                 hi: float) -> float:  # fmt: skip
    """`_pip_general` for one finger: bracketed Newton in ``t = B^2`` on [lo^2, hi^2]."""
    floor = 4e-16 * (a * c + a * b + b * c + abs(rhs))
    lo, hi = lo * lo, hi * hi
    g_lo = _numeric_g(lo, rhs, a, b, c, k)[0]
    g_hi = _numeric_g(hi, rhs, a, b, c, k)[0]
    x = lo - g_lo * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
    x = min(max(x, lo), hi)
    for _ in range(_NEWTON_MAX_ITER):
        g, dg = _numeric_g(x, rhs, a, b, c, k)
        if g < 0.0:
            lo = x
        elif g > 0.0:
            hi = x
        newton = False
        xn = 0.5 * (lo + hi)
        if dg != 0.0:
            xt = x - g / dg
            if lo <= xt <= hi:
                xn, newton = xt, True
        step = abs(xn - x)
        x = xn
        if (newton and step <= _NEWTON_STEP_TOL * max(abs(x), 1e-300)) or abs(g) <= floor:
            break
        if hi - lo <= 0.0:
            break
    return math.sqrt(max(x, 0.0))


@njit
def _pip_quintic_one(rhs: float, row: np.ndarray) -> float:
    """`_pip_quintic` for one finger, started from the table of `finger_table`."""
    c5, c3, c2, c1, c_sum = (row[_QUINTIC], row[_QUINTIC + 1], row[_QUINTIC + 2],
                             row[_QUINTIC + 3], row[_QUINTIC + 4])  # fmt: skip
    target = row[_B] * row[_C] + rhs
    c0 = -target
    floor = 4e-16 * (c_sum + abs(c0))
    # First table entry >= target (bisect_left), kept inside [1, size - 1].
    j_lo, j_hi = 0, _TABLE_SIZE
    while j_lo < j_hi:
        mid = (j_lo + j_hi) // 2
        if row[_TABLE_P + mid] < target:
            j_lo = mid + 1
        else:
            j_hi = mid
    j = min(max(j_lo, 1), _TABLE_SIZE - 1)
    p0, p1 = row[_TABLE_P + j - 1], row[_TABLE_P + j]
    lo, hi = row[_TABLE_X + j - 1], row[_TABLE_X + j]
    x = lo + (target - p0) * (hi - lo) / (p1 - p0)
    # The bracket of the table cell (the root lies in it as P increases).
    if not lo <= x <= hi:
        lo, hi = row[_TABLE_X], row[_TABLE_X + _TABLE_SIZE - 1]
        x = 0.5 * (lo + hi)
    for _ in range(_NEWTON_MAX_ITER):
        x2 = x * x
        g = (((c5 * x2 + c3) * x + c2) * x + c1) * x + c0
        if g < 0.0:
            lo = x
        elif g > 0.0:
            hi = x
        if abs(g) <= floor:
            break
        dg = ((5.0 * c5 * x2 + 3.0 * c3) * x + 2.0 * c2) * x + c1
        xn = x - g / dg if dg != 0.0 else lo - 1.0
        if lo <= xn <= hi:
            step = xn - x
            x = xn
            if -_NEWTON_STEP_TOL <= step <= _NEWTON_STEP_TOL:
                break
        else:
            x = 0.5 * (lo + hi)
            if hi - lo <= 0.0:
                break
    return 3.0 * math.acos(min(max(x, -1.0), 1.0))


@njit
def _pip_cubic_one(rhs: float, a: float, b: float, c: float, m_lo: float,
                   m_hi: float) -> float:  # fmt: skip
    """`_pip_cubic` for one finger (Cardano, the candidate nearest the bracket, polished)."""
    c3, c2, c1, c0 = 4.0 * a * c, 2.0 * a * b, b * c - 3.0 * a * c, -(a * b + rhs)
    e2, e1, e0 = c2 / c3, c1 / c3, c0 / c3
    shift = e2 / 3.0
    p = e1 - e2 * e2 / 3.0
    q = 2.0 * e2**3 / 27.0 - e2 * e1 / 3.0 + e0
    disc = (q / 2.0) ** 2 + (p / 3.0) ** 3
    x_lo, x_hi = math.cos(m_hi / 2.0), math.cos(m_lo / 2.0)
    if disc >= 0.0:
        sq = math.sqrt(disc)
        x = np.cbrt(-q / 2.0 + sq) + np.cbrt(-q / 2.0 - sq) - shift
    else:
        m = 2.0 * math.sqrt(-p / 3.0)
        phi = math.acos(min(max(3.0 * q / (p * m), -1.0), 1.0))
        x, best = 0.0, math.inf
        for i in range(3):  # the first of the candidates nearest the bracket
            v = m * math.cos(phi / 3.0 - _TWO_PI * i / 3.0) - shift
            out = max(x_lo - v, 0.0) + max(v - x_hi, 0.0)
            if out < best:
                x, best = v, out
    g = ((c3 * x + c2) * x + c1) * x + c0
    dg = (3.0 * c3 * x + 2.0 * c2) * x + c1
    if dg != 0.0 and abs(g / dg) < 1e-6:
        x -= g / dg
    return 2.0 * math.acos(min(max(x, -1.0), 1.0))


@njit
def _pip_one(rhs: float, row: np.ndarray) -> float:
    """`pip_from_reach` for one finger whose reach lies strictly inside the range."""
    a, b, c, k = row[_A], row[_B], row[_C], row[_K]
    m_lo, m_hi = row[_M_LO], row[_M_HI]
    method = int(row[_METHOD])
    if method == 0:  # quadratic
        p = a * b + b * c
        q0 = a * c + rhs
        x = 2.0 * q0 / (p + math.sqrt(max(p * p + 8.0 * a * c * q0, 0.0)))
        beta = math.acos(min(max(x, -1.0), 1.0))
    elif method == 1:
        beta = _pip_cubic_one(rhs, a, b, c, m_lo, m_hi)
    elif method == 2:
        beta = _pip_quintic_one(rhs, row)
    else:
        beta = _pip_numeric(rhs, a, b, c, k, m_lo, m_hi)
    # The polish step of `_polish`.
    kk = 1.0 + k
    u1, u2, u3 = kk * beta, beta, k * beta
    g = a * c * math.cos(u1) + a * b * math.cos(u2) + b * c * math.cos(u3) - rhs
    if beta > 1e-4:
        dg = (-0.5 * (a * c * kk * math.sin(u1) + a * b * math.sin(u2)
                      + b * c * k * math.sin(u3)) / beta)  # fmt: skip
    else:
        dg = _dg_dt(beta, a, b, c, k)
    t = beta * beta - g / dg
    if t >= 0.0:
        beta = math.sqrt(t)
    if beta < m_lo:
        return m_lo
    return m_hi if beta > m_hi else beta


@njit
def _wrap_one(angle: float) -> float:
    """An angle [rad] wrapped into [-pi, pi)."""
    return (angle + math.pi) % _TWO_PI - math.pi


@njit
def _solve_finger(lx: float, ly: float, lz: float, abd_raw: float, row: np.ndarray,
                  previous: np.ndarray, use_previous: bool, f: int, angles: np.ndarray,
                  residuals: np.ndarray, clamped: np.ndarray) -> None:  # fmt: skip
    """`solve_fingers` for finger `f` of one hand, the tip (lx, ly, lz) [m] in its base frame.

    Writes ``angles[4 f : 4 f + 4]`` [rad], ``residuals[f]`` [m] and ``clamped[f]``.
    """
    a, b, c, k = row[_A], row[_B], row[_C], row[_K]
    jc = False
    abd = abd_raw
    if abd < row[_ABD_LO]:
        abd, jc = row[_ABD_LO], True
    elif abd > row[_ABD_HI]:
        abd, jc = row[_ABD_HI], True
    sa, ca = math.sin(abd), math.cos(abd)
    u_x = lx
    u_z = ly * sa + lz * ca
    rhs = 0.5 * (u_x * u_x + u_z * u_z - row[_SUM_SQ])
    if rhs >= row[_F_LO] - row[_STRAIGHT_TOL]:
        beta = row[_M_LO]
        jc = jc or rhs > row[_F_LO]
    elif rhs <= row[_F_HI]:
        beta = row[_M_HI]
        jc = jc or rhs < row[_F_HI]
    else:
        beta = _pip_one(rhs, row)
    # The sign of B: in range, nearest the previous PIP angle when both signs are.
    pip = beta
    pip_lo, pip_hi = row[_PIP_LO], row[_PIP_HI]
    if pip_lo <= -beta <= pip_hi and (
        not (pip_lo <= beta <= pip_hi)
        or (use_previous and abs(-beta - previous[4 * f + 2]) < abs(beta - previous[4 * f + 2]))
    ):
        pip = -beta
    dip = k * pip
    cb, sb, cbc, sbc = math.cos(pip), math.sin(pip), math.cos(pip + dip), math.sin(pip + dip)
    w_z = a + b * cb + c * cbc
    w_x = b * sb + c * sbc
    flex = math.atan2(u_x, u_z) - math.atan2(w_x, w_z)
    if flex > math.pi:
        flex -= _TWO_PI
    elif flex < -math.pi:
        flex += _TWO_PI
    flex_lo, flex_hi = row[_FLEX_LO], row[_FLEX_HI]
    if not (flex_lo <= flex <= flex_hi):
        to_lo = abs(_wrap_one(flex - flex_lo))
        to_hi = abs(_wrap_one(flex - flex_hi))
        flex = flex_lo if to_lo <= to_hi else flex_hi
        jc = True
    # Forward kinematics of the result (the bent chain turned by the flexion).
    s_a, c_a = math.sin(flex), math.cos(flex)
    tz = c_a * w_z - s_a * w_x
    tx = s_a * w_z + c_a * w_x
    dx, dy, dz = tx - lx, tz * sa - ly, tz * ca - lz
    residual = math.sqrt(dx * dx + dy * dy + dz * dz)
    angles[4 * f] = abd
    angles[4 * f + 1] = flex
    angles[4 * f + 2] = pip
    angles[4 * f + 3] = dip
    residuals[f] = residual
    clamped[f] = jc and residual > CLAMP_TOLERANCE


@njit
def _solve_hand_points(points: np.ndarray, palm: np.ndarray, previous: np.ndarray, flags: int,
                       table: np.ndarray, angles: np.ndarray, residuals: np.ndarray,
                       clamped: np.ndarray) -> None:  # fmt: skip
    """`solve_hand` without the checks: writes (20,) angles, (5,) residuals and clamped."""
    n_pts = points.shape[1]
    use_previous = (flags & USE_PREVIOUS) != 0
    plane = (flags & FINGER_PLANE) != 0
    mirror = -1.0 if (flags & LEFT_HAND) != 0 else 1.0
    t0, t1, t2 = palm[0, 3], palm[1, 3], palm[2, 3]
    for f in range(5):
        row = table[f]
        lx = ly = lz = 0.0
        zz = yy = zy = 0.0
        for j in range(n_pts):
            d0, d1, d2 = points[f, j, 0] - t0, points[f, j, 1] - t1, points[f, j, 2] - t2
            # hand = R^T (p - t), mirrored for a left hand, minus the finger base ...
            v0 = mirror * (palm[0, 0] * d0 + palm[1, 0] * d1 + palm[2, 0] * d2) - row[_BASE]
            v1 = palm[0, 1] * d0 + palm[1, 1] * d1 + palm[2, 1] * d2 - row[_BASE + 1]
            v2 = palm[0, 2] * d0 + palm[1, 2] * d1 + palm[2, 2] * d2 - row[_BASE + 2]
            # ... then local = R_f^T v (the table holds R_f row-major).
            lx = row[_ROT] * v0 + row[_ROT + 3] * v1 + row[_ROT + 6] * v2
            ly = row[_ROT + 1] * v0 + row[_ROT + 4] * v1 + row[_ROT + 7] * v2
            lz = row[_ROT + 2] * v0 + row[_ROT + 5] * v1 + row[_ROT + 8] * v2
            zz += lz * lz
            yy += ly * ly
            zy += lz * ly
        eps = row[_AXIS_EPS]
        fallback = previous[4 * f] if use_previous else 0.0
        if plane:
            # Principal axis of the (z, y) projections, angle in (-pi/2, pi/2].
            if zz + yy <= eps * eps:
                abd_raw = fallback
            else:
                abd_raw = 0.5 * math.atan2(2.0 * zy, zz - yy)
                if abd_raw <= -0.5 * math.pi:
                    abd_raw += math.pi
        elif ly * ly + lz * lz <= eps * eps:
            abd_raw = fallback
        elif lz < 0.0:  # a curled finger, not one turned by 180 deg
            abd_raw = math.atan2(-ly, -lz)
        else:
            abd_raw = math.atan2(ly, lz)
        _solve_finger(lx, ly, lz, abd_raw, row, previous, use_previous, f, angles, residuals,
                      clamped)  # fmt: skip


@njit
def solve_hand(
    points: np.ndarray,
    palm: np.ndarray,
    previous: np.ndarray,
    flags: int,
    table: np.ndarray,
    out: np.ndarray,
    clamped: np.ndarray,
) -> int:
    """The whole IK of one hand (compiled): `solve_fingers` for its five fingers.

    Args:
        points: (5, P, 3) per finger, points [m] in the reference frame, the tip last
            (with `FINGER_PLANE`, all P join the abduction fit; else only the tip counts).
        palm: (4, 4) ``hand_to_ref``; checked with `is_rigid`.
        previous: (20,) previous angles [rad], read only with `USE_PREVIOUS`.
        flags: an OR of `USE_PREVIOUS` (among equivalent roots take the one nearest
            `previous`), `LEFT_HAND` (the mirror of the right) and `FINGER_PLANE`
            (abduction from the plane through the abduction axis that best fits the
            points, see `solve_fingers`, not from the tip alone).
        table: (5, `TABLE_COLUMNS`) the model's `finger_table`.
        out: (25,) written: the joint angles [rad] in `JOINT_NAMES` order, then the five
            tip residuals [m].
        clamped: (5,) bool, written: tips out of reach (clamped to the nearest reachable).

    Returns:
        `SOLVE_OK`, or `SOLVE_BAD_PALM` / `SOLVE_BAD_POINTS` (then nothing is written).
    """
    if not is_rigid(palm):
        return SOLVE_BAD_PALM
    for v in points.ravel():
        if not math.isfinite(v):
            return SOLVE_BAD_POINTS
    _solve_hand_points(points, palm, previous, flags, table, out[:20], out[20:25], clamped)
    return SOLVE_OK


@njit
def solve_hands(
    points: np.ndarray,
    palms: np.ndarray,
    previous: np.ndarray,
    flags: int,
    table: np.ndarray,
    angles: np.ndarray,
    residuals: np.ndarray,
    clamped: np.ndarray,
) -> None:
    """`solve_hand` for N hands in one compiled loop (no checks: the caller's job).

    Args:
        points: (N, 5, P, 3) points [m] in the reference frame, the tip last.
        palms: (N, 4, 4) ``hand_to_ref``, taken as rigid.
        previous: (N, 20) previous angles [rad], read only with `USE_PREVIOUS`.
        flags: as for `solve_hand`.
        table: (5, `TABLE_COLUMNS`) the model's `finger_table`.
        angles: (N, 20) written [rad].
        residuals: (N, 5) written [m].
        clamped: (N, 5) bool, written.
    """
    use_previous = (flags & USE_PREVIOUS) != 0
    for i in range(points.shape[0]):
        prev = previous[i] if use_previous else previous[0]
        _solve_hand_points(points[i], palms[i], prev, flags, table, angles[i], residuals[i],
                           clamped[i])  # fmt: skip


__all__ = [
    "FINGER_PLANE",
    "LEFT_HAND",
    "SOLVE_BAD_PALM",
    "SOLVE_BAD_POINTS",
    "SOLVE_OK",
    "TABLE_COLUMNS",
    "USE_PREVIOUS",
    "finger_table",
    "solve_hand",
    "solve_hands",
]
