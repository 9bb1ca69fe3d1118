"""The fit's solver: a small Levenberg-Marquardt with box bounds, compiled.

Projected steps keep the angles within their limits; for ``loss_scale`` > 0 the
silhouette residuals take a Cauchy loss (iteratively reweighted). Each iteration solves
the damped normal equations (21 x 21) by Cholesky (`_solve_spd`).
"""

from __future__ import annotations

import numpy as np

from handbridge.jit import njit
from handbridge.vision.model_fit.geometry import Cameras, CapsuleModel
from handbridge.vision.model_fit.residuals import (
    FitTerms,
    FitViews,
    _n_silhouette,
    _residuals_jacobian,
    _robust_cost,
)


@njit
def _solve_spd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with ``a x = b`` for a symmetric positive definite (n, n) ``a`` (Cholesky)."""
    n = len(b)
    ll = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= ll[i, k] * ll[j, k]
            if i == j:
                ll[i, i] = np.sqrt(max(s, 1e-300))
            else:
                ll[i, j] = s / ll[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= ll[i, k] * y[k]
        y[i] = s / ll[i, i]
    out = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= ll[k, i] * out[k]
        out[i] = s / ll[i, i]
    return out


@njit
def _lm_fit(
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    iters: int,
    loss_scale: float,
    terms: FitTerms,
    hand: CapsuleModel,
    cameras: Cameras,
    views: FitViews,
) -> tuple[np.ndarray, float, int, int]:
    """Levenberg-Marquardt with box bounds (projected steps) and, for ``loss_scale`` > 0,
    a Cauchy loss on the silhouette residuals (iteratively reweighted).

    At most ``iters`` iterations; stops early when a step no longer lowers the cost by
    1e-4 of it. The Jacobian is evaluated with an iteration's first trial step (which
    mostly holds) and, for a later trial, only once it holds (after a rejection most
    fail); the last iteration's trials evaluate the residuals alone (no step follows).
    Returns the parameters (21,), the rms [px] of the plain silhouette residuals there,
    the number of residual evaluations (the start and every trial step) and of Jacobians.
    """
    n_sil = _n_silhouette(hand, views)
    m = n_sil + 21 + 15
    res = np.empty(m)
    jac = np.empty((m, 21))
    res_n = np.empty(m)
    jac_n = np.empty((m, 21))
    x = np.minimum(np.maximum(x0, lo), hi)
    _residuals_jacobian(x, terms, hand, cameras, views, True, res, jac)
    cost = _robust_cost(res, n_sil, loss_scale)
    nfev = 1
    njac = 1
    lam = 1e-3
    gain = 0.0
    wts = np.ones(m)
    for it in range(iters):
        # the last iteration's trial steps need no Jacobian (none follows)
        more = it < iters - 1
        if loss_scale > 0.0:
            for i in range(n_sil):
                wts[i] = 1.0 / (1.0 + (res[i] / loss_scale) ** 2)
            sw = np.sqrt(wts)
            jw = jac * sw[:, None]
            a = jw.T @ jw
            g = jw.T @ (res * sw)
        else:  # plain least squares: unit weights (the same sums)
            a = jac.T @ jac
            g = jac.T @ res
        improved = False
        for attempt in range(4):
            aa = a.copy()
            for p in range(21):
                aa[p, p] += lam * (a[p, p] + 1e-9)
            step = _solve_spd(aa, -g)
            xn = np.minimum(np.maximum(x + step, lo), hi)
            # a first trial step mostly holds (its Jacobian is then needed); after a
            # rejection most fail: their residuals alone, the Jacobian once one holds
            first = attempt == 0
            _residuals_jacobian(xn, terms, hand, cameras, views, more and first, res_n, jac_n)
            nfev += 1
            njac += int(more and first)
            cn = _robust_cost(res_n, n_sil, loss_scale)
            if cn < cost:
                improved = True
                gain = cost - cn
                x = xn
                res[:] = res_n
                if more and not first:
                    _residuals_jacobian(x, terms, hand, cameras, views, True, res_n, jac_n)
                    njac += 1
                if more:
                    jac[:, :] = jac_n
                cost = cn
                lam = max(lam * 0.3, 1e-7)
                break
            lam *= 8.0
        if not improved or gain <= 1e-4 * cost:
            break
    rms = 0.0
    for i in range(n_sil):
        rms += res[i] * res[i]
    return x, np.sqrt(rms / max(n_sil, 1)), nfev, njac
