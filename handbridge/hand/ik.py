"""Closed-form inverse kinematics of the fingers (thesis 4.1, eq. 4.8-4.11).

Every finger (the thumb too, in the simplified model of thesis Fig. 4.5) is the same
chain, written in its *finger base frame* (origin at the finger base, i.e. the MCP, or
the CMC for the thumb):

- ``z_f``: the direction of the extended finger at zero abduction;
- ``x_f``: the abduction axis, and the side the finger flexes toward (the palm side);
- ``y_f = z_f × x_f``.

Joint angles of a finger, in `JOINT_NAMES` order: ``abd`` (about ``x_f``, fixed in the
palm; positive turns the finger from ``z_f`` toward ``+y_f``), then the planar chain in
the abducted plane spanned by ``x_f`` and the turned ``z_f``: ``A`` (the MCP flexion),
``B`` (the PIP) and ``C`` (the DIP), each positive toward ``+x_f``. With link lengths
``a, b, c`` the tip in the plane is (eq. 4.8-4.9)::

    z = a cos A + b cos(A + B) + c cos(A + B + C)
    x = a sin A + b sin(A + B) + c sin(A + B + C)

With the tendon coupling ``C = K B`` the tip's distance ``r`` from the base fixes ``B``
alone (eq. 4.10-4.11)::

    (r^2 - a^2 - b^2 - c^2) / 2 = a c cos((1 + K) B) + a b cos B + b c cos(K B)

which is a polynomial for rational K: with ``x = cos(B)`` a quadratic for K = 1, with
``x = cos(B / 2)`` a cubic for K = 1/2 (both solved in closed form here), with
``x = cos(B / 3)`` the quintic of eq. 4.1-4.7 for K = 2/3 (no closed form: safeguarded
Newton on the bracket that holds the single root in range). Any other K in [0, 1] is
solved numerically in ``t = B^2`` (the right side is even in B, so smooth in ``B^2``).
Then ``A`` is the tip's polar angle in the plane minus the angle the bent chain adds, and
the abduction is the tip's angle about ``x_f``.

The right side of eq. 4.11 decreases strictly in ``|B|`` over the joint range (the model
checks this), so at most one ``|B|`` matches a reach; its sign is chosen to lie in the
range, nearest a previous solution when one is given (the reach of ``B`` and ``-B`` is
the same). A tip out of reach is clamped joint by joint: abduction to its range (the tip
projected onto the finger plane), ``|B|`` to its range (the nearest reach), then ``A``
to its range; the residual is the distance [m] from the asked-for tip to the model's.
Nothing returns NaN for a finite input.

Two implementations of the same solution: `solve_fingers` here, vectorised numpy over
any number of hands (no Python loop over hands or fingers), and
`handbridge.hand.ik_compiled.solve_hand`, one hand compiled with numba (`handbridge.jit`)
for the single-hand latency, where numpy's per-call overhead would dominate; the tests
check that they agree.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandModelError

CLAMP_TOLERANCE: Final = 1e-9
"""A fingertip further than this [m] from the model's reachable set is flagged clamped."""

_NEWTON_MAX_ITER: Final = 60
_NEWTON_STEP_TOL: Final = 1e-7
_STRAIGHT_ULPS: Final = 8.0
_TWO_PI: Final = 2.0 * np.pi


class FingerIK(NamedTuple):
    """Batched solution for fingers, ``...`` = any batch shape (e.g. (N, 5)).

    Attributes:
        angles: (..., 4) abd, A (MCP flexion), B (PIP), C = K B (DIP) [rad].
        residuals: (...,) distance [m] from the asked-for tip to the solution's tip.
        clamped: (...,) True where a joint had to be held at a limit (the tip out of
            reach within the ranges) and the tip missed by more than `CLAMP_TOLERANCE`.
        joint_clamped: (..., 4) True where a joint was held at a limit because the
            unclamped solution lay beyond it (the coupled joint follows the PIP).
    """

    angles: np.ndarray
    residuals: np.ndarray
    clamped: np.ndarray
    joint_clamped: np.ndarray


def finger_points(angles: ArrayLike, links: ArrayLike) -> np.ndarray:
    """Forward kinematics of fingers in their base frames.

    Args:
        angles: (..., 4) abd, A, B, C [rad] (C is used as given, not recomputed).
        links: (..., 3) link lengths a, b, c [m], broadcast against ``angles[..., 0]``.

    Returns:
        (..., 3, 3) the ends of the three links (PIP, DIP, tip; for the thumb MCP, IP,
        tip) in the finger base frame [m].
    """
    q = np.asarray(angles, dtype=np.float64)
    ln = np.asarray(links, dtype=np.float64)
    phi = np.cumsum(q[..., 1:4], axis=-1)  # (..., 3) link directions in the plane
    seg_z = ln * np.cos(phi)
    seg_x = ln * np.sin(phi)
    pz = np.cumsum(seg_z, axis=-1)
    px = np.cumsum(seg_x, axis=-1)
    abd = q[..., 0:1]
    out = np.empty((*pz.shape, 3))
    out[..., 0] = px
    out[..., 1] = pz * np.sin(abd)
    out[..., 2] = pz * np.cos(abd)
    return out


def finger_tips(angles: ArrayLike, links: ArrayLike) -> np.ndarray:
    """(..., 3) fingertips [m] in the finger base frames (see `finger_points`)."""
    return finger_points(angles, links)[..., 2, :]


def reach_rhs(beta: ArrayLike, a: ArrayLike, b: ArrayLike, c: ArrayLike,
              k: ArrayLike) -> np.ndarray:  # fmt: skip
    """Right side of eq. 4.11, ``a c cos((1+K)B) + a b cos B + b c cos(K B)`` [m^2]."""
    beta = np.asarray(beta, dtype=np.float64)
    a, b, c, k = (np.asarray(v, dtype=np.float64) for v in (a, b, c, k))
    return a * c * np.cos((1.0 + k) * beta) + a * b * np.cos(beta) + b * c * np.cos(k * beta)


def check_monotone_reach(links: ArrayLike, coupling: float, beta_max: float) -> None:
    """Raise `HandModelError` unless eq. 4.11's right side falls strictly on [0, beta_max].

    That makes the PIP angle a function of the fingertip's reach: the closed-form
    solution relies on it to pick the one root in range.
    """
    a, b, c = (float(v) for v in np.asarray(links, dtype=np.float64))
    beta = np.linspace(0.0, beta_max, 2049)[1:]
    k = coupling
    slope = -(a * c * (1 + k) * np.sin((1 + k) * beta) + a * b * np.sin(beta)
              + b * c * k * np.sin(k * beta))  # fmt: skip
    if np.any(slope >= 0.0):
        bad = float(np.rad2deg(beta[np.argmax(slope >= 0.0)]))
        raise HandModelError(
            f"the reach of a finger with links {a:.4f}, {b:.4f}, {c:.4f} m and coupling "
            f"{k} stops shrinking at PIP {bad:.1f} deg, inside the PIP range up to "
            f"{np.rad2deg(beta_max):.1f} deg: lower the PIP limit or the coupling"
        )


# --- the PIP angle from the reach: eq. 4.11 solved per K ---------------------------------


def _bracketed_newton(
    fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    lo: np.ndarray,
    hi: np.ndarray,
    x0: np.ndarray,
    rows: np.ndarray,
    g_floor: np.ndarray,
) -> np.ndarray:
    """Root of an increasing function on [lo, hi] (a sign change is guaranteed).

    ``fn(x, rows) -> (g, dg)`` evaluates at the subset ``rows`` of the batch; an entry
    is converged when its step is below an ulp or ``|g|`` is down to ``g_floor`` (the
    rounding level of g). Newton steps that leave the bracket are replaced by
    bisection; converged entries drop out of the working set, so the loop runs over
    iterations, never over elements.
    """
    x = x0.copy()
    lo = lo.copy()
    hi = hi.copy()
    active = np.arange(x.size)
    for _ in range(_NEWTON_MAX_ITER):
        xa = x[active]
        g, dg = fn(xa, rows[active])
        la = np.where(g < 0.0, xa, lo[active])
        ha = np.where(g > 0.0, xa, hi[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = xa - g / dg
        # Closed bracket: a converged step below one ulp leaves xn on the bracket end.
        outside = ~((xn >= la) & (xn <= ha))
        xn = np.where(outside, 0.5 * (la + ha), xn)
        step = np.abs(xn - xa)
        x[active] = xn
        lo[active] = la
        hi[active] = ha
        # Quadratic convergence: after a Newton step below 1e-7 the error is ~1e-14, and
        # every caller ends with a polish step on the trigonometric form (`_polish`).
        done = (
            (~outside & (step <= _NEWTON_STEP_TOL * np.maximum(np.abs(xn), 1e-300)))
            | (np.abs(g) <= g_floor[active])
            | (ha - la <= 0.0)
        )
        active = active[~done]
        if active.size == 0:
            break
    return x


def _chord_started_newton(
    fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    lo: np.ndarray,
    hi: np.ndarray,
    g_floor: np.ndarray,
) -> np.ndarray:
    """`_bracketed_newton` on the whole batch, started where the chord through the bracket
    ends crosses zero (regula falsi; the bracket's middle where the chord is flat)."""
    rows = np.arange(np.size(lo))
    g_lo, _ = fn(lo, rows)
    g_hi, _ = fn(hi, rows)
    with np.errstate(divide="ignore", invalid="ignore"):
        x0 = lo - g_lo * (hi - lo) / (g_hi - g_lo)
    x0 = np.where(np.isfinite(x0), np.clip(x0, lo, hi), 0.5 * (lo + hi))
    return _bracketed_newton(fn, lo, hi, x0, rows, g_floor)


def _pip_quadratic(rhs: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
                   lo: np.ndarray, hi: np.ndarray) -> np.ndarray:  # fmt: skip
    """K = 1: ``2ac x^2 + (ab + bc) x - (ac + rhs) = 0`` in ``x = cos B``, closed form."""
    p = a * b + b * c
    q0 = a * c + rhs
    disc = np.maximum(p * p + 8.0 * a * c * q0, 0.0)
    # The larger root, in the form without cancellation (p > 0, sqrt(disc) >= 0).
    x = 2.0 * q0 / (p + np.sqrt(disc))
    return np.arccos(np.clip(x, -1.0, 1.0))


def _pip_cubic(rhs: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
               lo: np.ndarray, hi: np.ndarray) -> np.ndarray:  # fmt: skip
    """K = 1/2: ``4ac x^3 + 2ab x^2 + (bc - 3ac) x - (ab + rhs) = 0`` in ``x = cos(B/2)``.

    Closed form (Cardano, trigonometric form when there are three real roots); the root
    in the bracket ``[cos(hi/2), cos(lo/2)]`` is kept and polished by one Newton step.
    """
    c3 = 4.0 * a * c
    c2 = 2.0 * a * b
    c1 = b * c - 3.0 * a * c
    c0 = -(a * b + rhs)
    # Depressed cubic t^3 + p t + q = 0 with x = t - c2 / (3 c3).
    e2, e1, e0 = c2 / c3, c1 / c3, c0 / c3
    shift = e2 / 3.0
    p = e1 - e2 * e2 / 3.0
    q = 2.0 * e2**3 / 27.0 - e2 * e1 / 3.0 + e0
    disc = (q / 2.0) ** 2 + (p / 3.0) ** 3
    x_lo = np.cos(hi / 2.0)
    x_hi = np.cos(lo / 2.0)
    # One real root (disc >= 0): Cardano with real cube roots.
    sq = np.sqrt(np.maximum(disc, 0.0))
    one = np.cbrt(-q / 2.0 + sq) + np.cbrt(-q / 2.0 - sq) - shift
    # Three real roots (disc < 0, so p < 0): t_k = 2 sqrt(-p/3) cos(phi/3 - 2 pi k / 3).
    m = 2.0 * np.sqrt(np.maximum(-p / 3.0, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        arg = np.where(disc < 0.0, 3.0 * q / (p * m), 0.0)
    phi = np.arccos(np.clip(arg, -1.0, 1.0))
    k = np.arange(3).reshape(3, *([1] * np.ndim(rhs)))
    three = m * np.cos(phi / 3.0 - _TWO_PI * k / 3.0) - shift  # (3, ...)
    cand = np.where(disc < 0.0, three, one)  # (3, ...); all equal when one root
    # Distance of each candidate outside the bracket; keep the nearest (0 = inside).
    out = np.maximum(x_lo - cand, 0.0) + np.maximum(cand - x_hi, 0.0)
    x = np.take_along_axis(cand, np.argmin(out, axis=0)[None], axis=0)[0]
    g = ((c3 * x + c2) * x + c1) * x + c0
    dg = (3.0 * c3 * x + 2.0 * c2) * x + c1
    with np.errstate(divide="ignore", invalid="ignore"):
        polished = x - g / dg
    x = np.where(np.isfinite(polished) & (np.abs(polished - x) < 1e-6), polished, x)
    return 2.0 * np.arccos(np.clip(x, -1.0, 1.0))


def _pip_quintic(rhs: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray) -> np.ndarray:  # fmt: skip
    """K = 2/3: eq. 4.1-4.7 in ``x = cos(B/3)``, halved::

    16ac x^5 + (4ab - 20ac) x^3 + 2bc x^2 + (5ac - 3ab) x - (bc + rhs) = 0
    """
    c5 = 16.0 * a * c
    c3 = 4.0 * a * b - 20.0 * a * c
    c2 = 2.0 * b * c
    c1 = 5.0 * a * c - 3.0 * a * b
    c0 = -(b * c + rhs)

    def poly(x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x2 = x * x
        g = (((c5[rows] * x2 + c3[rows]) * x + c2[rows]) * x + c1[rows]) * x + c0[rows]
        dg = ((5.0 * c5[rows] * x2 + 3.0 * c3[rows]) * x + 2.0 * c2[rows]) * x + c1[rows]
        return g, dg

    x_lo = np.cos(hi / 3.0)
    x_hi = np.cos(lo / 3.0)
    # One more Newton step after |g| reaches this floor moves x by far less than 1e-12.
    floor = 4e-16 * (np.abs(c5) + np.abs(c3) + np.abs(c2) + np.abs(c1) + np.abs(c0))
    x = _chord_started_newton(poly, x_lo, x_hi, floor)
    return 3.0 * np.arccos(np.clip(x, -1.0, 1.0))


def _pip_general(rhs: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray, k: float) -> np.ndarray:  # fmt: skip
    """Any K: safeguarded Newton on eq. 4.11 in ``t = B^2`` (smooth, as the side is even)."""
    kk = 1.0 + k

    def fn(t: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        beta = np.sqrt(np.maximum(t, 0.0))
        ar, br, cr = a[rows], b[rows], c[rows]
        g = reach_rhs(beta, ar, br, cr, k) - rhs[rows]
        # dg/dt = f'(B) / (2B), written with sinc so that it is finite at B = 0.
        dg = -0.5 * (ar * cr * kk * kk * np.sinc(kk * beta / np.pi)
                     + ar * br * np.sinc(beta / np.pi)
                     + br * cr * k * k * np.sinc(k * beta / np.pi))  # fmt: skip
        # g decreases in t; the solver wants an increasing function.
        return -g, -dg

    t_lo, t_hi = lo * lo, hi * hi
    floor = 4e-16 * (a * c + a * b + b * c + np.abs(rhs))
    t = _chord_started_newton(fn, t_lo, t_hi, floor)
    return np.sqrt(np.maximum(t, 0.0))


def _polish(beta: np.ndarray, rhs: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray,
            k: float) -> np.ndarray:  # fmt: skip
    """One Newton step on eq. 4.11 itself in ``t = B^2``.

    The polynomial roots are found in ``x = cos(B / q)``, where the rounding of the
    coefficients limits |B| to ~1e-14 / B; the trigonometric form in ``t`` is as well
    conditioned as the data (~1e-16 / B), so one step recovers the difference.
    """
    kk = 1.0 + k
    g = reach_rhs(beta, a, b, c, k) - rhs
    dg = -0.5 * (a * c * kk * kk * np.sinc(kk * beta / np.pi) + a * b * np.sinc(beta / np.pi)
                 + b * c * k * k * np.sinc(k * beta / np.pi))  # fmt: skip
    t = beta * beta - g / dg
    return np.where(t >= 0.0, np.sqrt(np.maximum(t, 0.0)), beta)


def coupling_method(coupling: float) -> str:
    """Which solution eq. 4.11 gets for this coupling K: a name for logs and tests."""
    if coupling == 1.0:
        return "quadratic"
    if coupling == 0.5:
        return "cubic"
    if abs(coupling - 2.0 / 3.0) < 1e-12:
        return "quintic"
    return "numeric"


def pip_from_reach(
    rhs: ArrayLike,
    links: ArrayLike,
    coupling: float,
    lo: ArrayLike,
    hi: ArrayLike,
    f_lo: ArrayLike | None = None,
    f_hi: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve eq. 4.11 for ``|B|`` within ``[lo, hi]`` (0 <= lo < hi), batched.

    Args:
        rhs: (M,) the left side ``(r^2 - a^2 - b^2 - c^2) / 2`` [m^2].
        links: (M, 3) link lengths a, b, c [m].
        coupling: K in [0, 1], the same for the whole batch.
        lo, hi: (M,) range of ``|B|`` [rad].
        f_lo, f_hi: optional (M,) eq. 4.11's right side at ``lo`` and ``hi`` (constants
            of the model: pass them to save the work).

    Returns:
        ``(beta, clamped)``: (M,) ``|B|`` [rad] in ``[lo, hi]`` and (M,) whether the reach
        lay beyond what the range allows (then ``beta`` is the nearest limit).
    """
    rhs = np.asarray(rhs, dtype=np.float64)
    ln = np.asarray(links, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    a, b, c = ln[..., 0], ln[..., 1], ln[..., 2]
    # The right side at the ends: the longest and the shortest reach in range.
    f_lo = reach_rhs(lo, a, b, c, coupling) if f_lo is None else np.asarray(f_lo)
    f_hi = reach_rhs(hi, a, b, c, coupling) if f_hi is None else np.asarray(f_hi)
    # Within rounding of the straight finger's reach, the finger is straight: near B = 0
    # the reach is flat in B, so an ulp of r^2 would otherwise read as ~1e-8 rad of PIP.
    too_far = rhs >= f_lo - _STRAIGHT_ULPS * np.finfo(float).eps * (a * b + a * c + b * c)
    too_near = rhs <= f_hi
    beta = np.where(too_far, lo, hi)
    inner = np.flatnonzero(~(too_far | too_near))
    if inner.size:
        args = (rhs[inner], a[inner], b[inner], c[inner], lo[inner], hi[inner])
        method = coupling_method(coupling)
        if method == "quadratic":
            sol = _pip_quadratic(*args)
        elif method == "cubic":
            sol = _pip_cubic(*args)
        elif method == "quintic":
            sol = _pip_quintic(*args)
        else:
            sol = _pip_general(*args, k=coupling)
        sol = _polish(sol, *args[:4], k=coupling)
        beta[inner] = np.clip(sol, lo[inner], hi[inner])
    clamped = (rhs > f_lo) | (rhs < f_hi)
    return beta, clamped


# --- the whole finger ----------------------------------------------------------------------


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped into [-pi, pi)."""
    return (angle + np.pi) % _TWO_PI - np.pi


def _wrap_difference(angle: np.ndarray) -> np.ndarray:
    """A difference of two angles in [-pi, pi] (so within (-2 pi, 2 pi)) wrapped to [-pi, pi]."""
    return np.where(
        angle > np.pi, angle - _TWO_PI, np.where(angle < -np.pi, angle + _TWO_PI, angle)
    )


def _clamp_circular(angle: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Clamp angles in [-pi, pi) to [lo, hi], going to the nearer limit around the circle."""
    inside = (angle >= lo) & (angle <= hi)
    to_lo = np.abs(_wrap(angle - lo))
    to_hi = np.abs(_wrap(angle - hi))
    return np.where(inside, angle, np.where(to_lo <= to_hi, lo, hi))


def solve_fingers(
    tips: ArrayLike,
    links: ArrayLike,
    couplings: ArrayLike,
    limits: ArrayLike,
    previous: ArrayLike | None = None,
    plane_points: ArrayLike | None = None,
) -> FingerIK:
    """Joint angles of fingers whose tips are given in their own base frames.

    Args:
        tips: (N, F, 3) fingertips [m] in each finger's base frame.
        links: (F, 3) link lengths a, b, c [m] per finger.
        couplings: (F,) K per finger (C = K B).
        limits: (F, 4, 2) lower/upper limits [rad] of abd, A, B, C per finger (the C
            row is not used: C follows B).
        previous: optional (N, F, 4) previous angles [rad]; among equally good
            solutions (the sign of B when the PIP range holds both, the abduction when
            the tip lies on the abduction axis) the one nearest it is taken.
        plane_points: optional (N, F, P, 3) more points of each finger [m] (e.g. the
            PIP and DIP keypoints) in its base frame. The abduction is then the plane
            through the abduction axis that best fits them and the tip (least squares),
            not the tip's angle alone: better conditioned when a curled tip comes near
            the axis. The planar solution still uses the tip.

    Returns:
        A `FingerIK` with (N, F, ...) arrays.
    """
    p = np.asarray(tips, dtype=np.float64)
    ln = np.asarray(links, dtype=np.float64)
    ks = np.asarray(couplings, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    n, nf = p.shape[0], p.shape[1]
    if p.shape != (n, nf, 3) or ln.shape != (nf, 3) or ks.shape != (nf,) or lim.shape != (nf, 4, 2):
        raise HandModelError(
            f"solve_fingers: inconsistent shapes tips {p.shape}, links {ln.shape}, "
            f"couplings {ks.shape}, limits {lim.shape}"
        )
    prev = None if previous is None else np.asarray(previous, dtype=np.float64)
    lx, ly, lz = p[..., 0], p[..., 1], p[..., 2]

    # Abduction: the tip's angle about x_f, in (-pi/2, pi/2] (a tip behind the base,
    # lz < 0, is a curled finger, not one turned by 180 deg).
    scale = np.sum(ln, axis=-1)  # (F,) finger length, for a relative degeneracy test
    if plane_points is None:
        sgn = np.where(lz < 0.0, -1.0, 1.0)
        abd_raw = np.arctan2(sgn * ly, sgn * lz)
        on_axis = np.hypot(ly, lz) <= 1e-12 * scale
    else:
        # Best line through the origin of the (z, y) projections: principal axis of
        # their second moments, angle in (-pi/2, pi/2].
        extra = np.asarray(plane_points, dtype=np.float64)
        if extra.ndim != 4 or extra.shape[:2] != (n, nf) or extra.shape[3] != 3:
            raise HandModelError(f"plane_points must have shape (N, F, P, 3), got {extra.shape}")
        pts = np.concatenate([extra, p[:, :, None, :]], axis=2)
        zz = np.sum(pts[..., 2] ** 2, axis=-1)
        yy = np.sum(pts[..., 1] ** 2, axis=-1)
        zy = np.sum(pts[..., 2] * pts[..., 1], axis=-1)
        abd_raw = 0.5 * np.arctan2(2.0 * zy, zz - yy)
        abd_raw = np.where(abd_raw <= -0.5 * np.pi, abd_raw + np.pi, abd_raw)
        on_axis = zz + yy <= (1e-12 * scale) ** 2
    fallback = prev[..., 0] if prev is not None else np.zeros_like(abd_raw)
    abd_raw = np.where(on_axis, fallback, abd_raw)
    abd = np.clip(abd_raw, lim[:, 0, 0], lim[:, 0, 1])
    abd_clamped = (abd_raw < lim[:, 0, 0]) | (abd_raw > lim[:, 0, 1])

    # The tip in the (possibly clamped) finger plane: nearest point of that plane.
    s_abd, c_abd = np.sin(abd), np.cos(abd)
    u_x = lx
    u_z = ly * s_abd + lz * c_abd
    a, b, c = ln[:, 0], ln[:, 1], ln[:, 2]
    rhs = 0.5 * (u_x * u_x + u_z * u_z - (a * a + b * b + c * c))

    # |B| range from the signed PIP range, and which signs it allows.
    b_lo, b_hi = lim[:, 2, 0], lim[:, 2, 1]
    straddles = (b_lo < 0.0) & (b_hi > 0.0)
    m_lo = np.where(straddles, 0.0, np.minimum(np.abs(b_lo), np.abs(b_hi)))
    m_hi = np.maximum(np.abs(b_lo), np.abs(b_hi))
    beta = np.empty((n, nf))
    b_clamped = np.empty((n, nf), dtype=bool)
    for k in np.unique(ks):  # one pass per distinct coupling (usually one), not per hand
        cols = np.flatnonzero(ks == k)
        sel = (slice(None), cols)
        shape = (n, cols.size)
        bb, cc = pip_from_reach(
            rhs[sel].ravel(),
            np.broadcast_to(ln[cols], (*shape, 3)).reshape(-1, 3),
            float(k),
            np.broadcast_to(m_lo[cols], shape).ravel(),
            np.broadcast_to(m_hi[cols], shape).ravel(),
            f_lo=np.broadcast_to(
                reach_rhs(m_lo[cols], a[cols], b[cols], c[cols], k), shape
            ).ravel(),
            f_hi=np.broadcast_to(
                reach_rhs(m_hi[cols], a[cols], b[cols], c[cols], k), shape
            ).ravel(),
        )
        beta[sel] = bb.reshape(shape)
        b_clamped[sel] = cc.reshape(shape)
    if np.any(straddles | (b_hi <= 0.0)):
        pos_ok = (beta >= b_lo) & (beta <= b_hi)
        neg_ok = (-beta >= b_lo) & (-beta <= b_hi)
        if prev is not None:
            prefer_neg = np.abs(-beta - prev[..., 2]) < np.abs(beta - prev[..., 2])
        else:
            prefer_neg = np.zeros_like(pos_ok)
        pip = np.where(neg_ok & (~pos_ok | prefer_neg), -beta, beta)
    else:
        pip = beta
    dip = ks * pip

    # MCP flexion: the tip's polar angle in the plane minus the bend the chain adds.
    s_b, c_b = np.sin(pip), np.cos(pip)
    s_bc, c_bc = np.sin(pip + dip), np.cos(pip + dip)
    w_z = a + b * c_b + c * c_bc
    w_x = b * s_b + c * s_bc
    flex_raw = _wrap_difference(np.arctan2(u_x, u_z) - np.arctan2(w_x, w_z))
    flex = _clamp_circular(flex_raw, lim[:, 1, 0], lim[:, 1, 1])
    flex_clamped = flex != flex_raw

    # The model's tip for these angles (rotating the bent chain by the flexion).
    s_a, c_a = np.sin(flex), np.cos(flex)
    t_z = c_a * w_z - s_a * w_x
    t_x = s_a * w_z + c_a * w_x
    dx, dy, dz = t_x - lx, t_z * s_abd - ly, t_z * c_abd - lz
    residuals = np.sqrt(dx * dx + dy * dy + dz * dz)
    angles = np.stack([abd, flex, pip, dip], axis=-1)
    joint_clamped = np.stack([abd_clamped, flex_clamped, b_clamped, b_clamped], axis=-1)
    clamped = np.any(joint_clamped, axis=-1) & (residuals > CLAMP_TOLERANCE)
    return FingerIK(angles, residuals, clamped, joint_clamped)


__all__ = [
    "CLAMP_TOLERANCE",
    "FingerIK",
    "check_monotone_reach",
    "coupling_method",
    "finger_points",
    "finger_tips",
    "pip_from_reach",
    "reach_rhs",
    "solve_fingers",
]
