"""The fit's residuals and their Jacobian, compiled: one kernel for one parameter
vector (`_residuals_jacobian`), its robust cost and a batch of costs (ranking starts).

Residuals, in order: per view (left, right) the inside term of every inside sample (one
sided: an axis point should lie ``inside_margin`` of its projected radius inside the
mask), then per view every contour point's signed distance to the nearest projected
capsule surface, the 21 prior terms and 15 tip terms (`FitTerms`). Units: pixels for the
silhouette terms; the prior and tip terms are divided by their sigmas.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from handbridge.jit import njit
from handbridge.vision.model_fit.geometry import (
    _N_SEG,
    Cameras,
    CapsuleModel,
    _hand_points,
    _project_points,
    _rotation,
)
from handbridge.vision.model_fit.silhouette import Silhouette, _sdf_at


class FitTerms(NamedTuple):
    """One start's priors, anchors and the residuals' weights (kernel input).

    Attributes:
        r0: (3, 3) base rotation; ``x[:3]`` is a rotation vector relative to it.
        prior: (21,) centre of the prior terms (parameters).
        inv_sigma: (21,) 1 / sigma of each prior term [1/rad, 1/m].
        tips: (5, 3) [m] measured tips (left camera frame; zero where unmeasured).
        tips_w: (5,) [1/m] weight of each tip's residual (0: unmeasured).
        weights: (3,) inside weight, contour weight, inside margin.
        steps: (21,) forward-difference steps of the geometry's Jacobian.
    """

    r0: np.ndarray
    prior: np.ndarray
    inv_sigma: np.ndarray
    tips: np.ndarray
    tips_w: np.ndarray
    weights: np.ndarray
    steps: np.ndarray


class FitViews(NamedTuple):
    """The two silhouettes as the kernels take them (`fit_views`).

    Attributes:
        sdf_l, sdf_r: (h, w) [px] signed distance grids of the left and right view.
        origins: (2, 3) per view the centre (u, v) [px] of cell (0, 0) and the pixels
            per cell.
        cont_l, cont_r: (C, 2) [px] sub-sampled contours.
    """

    sdf_l: np.ndarray
    sdf_r: np.ndarray
    origins: np.ndarray
    cont_l: np.ndarray
    cont_r: np.ndarray


def fit_views(views: tuple[Silhouette, Silhouette]) -> FitViews:
    """The kernels' `FitViews` of the left and right `Silhouette`."""
    origins = np.array(
        [[*views[0].origin, views[0].scale], [*views[1].origin, views[1].scale]],
        dtype=np.float64,
    )  # (2, 3): cell (0, 0) centre [px], pixels per cell
    return FitViews(views[0].sdf, views[1].sdf, origins, views[0].contour, views[1].contour)


@njit
def _n_silhouette(hand: CapsuleModel, views: FitViews) -> int:
    """Number of silhouette residuals (inside terms and contour terms of both views)."""
    return 2 * len(hand.in_r) + len(views.cont_l) + len(views.cont_r)


@njit
def _residuals_jacobian(
    x: np.ndarray,
    terms: FitTerms,
    hand: CapsuleModel,
    cameras: Cameras,
    views: FitViews,
    want_jac: bool,
    res: np.ndarray,
    jac: np.ndarray,
) -> None:
    """Residuals (M,) and, with ``want_jac``, their Jacobian (M, 21) in one pass, of the
    parameters ``x`` (21,) (see `FitTerms`, `FitViews`; ``weights`` and ``steps`` are the
    terms').

    Residuals, in order: per view (left, right) the inside term of every inside sample
    (``weights[0] * max(weights[2] * projected radius - sdf, 0)`` [px]), then per view
    every contour point's signed distance to the nearest projected capsule surface
    (``weights[1] *`` [px]); the 21 prior terms ``(x - prior) * inv_sigma``; 15 tip terms
    ``(tip - tips) * tips_w`` (zero weight: unmeasured).

    The Jacobian is analytic in the image quantities (the signed distance's bilinear
    gradient, the point-to-segment distance's derivative with respect to the projected
    capsule ends and radii) chained with forward differences (``steps``, (21,)) of the
    model geometry (the projected model points and depths; cheap and smooth: a wrist
    parameter moves the hand-frame points rigidly, an angle moves one finger's points).
    Block sparse: a point carries the derivatives of the six wrist parameters and of its
    finger's three angles (`_point_fingers`), and a row fills only those columns (the
    others stay zero; the same values as the dense chain, bit for bit).
    """
    r0, prior, inv_sigma, tips, tips_w, weights, steps = terms
    cams, dists, rot_r, tr_r = cameras
    sdf_l, sdf_r, origins, cont_l, cont_r = views
    in_r, seg_r = hand.in_r, hand.seg_r
    n_in = len(in_r)
    n_pts = 2 * _N_SEG + n_in + 5
    hp = np.empty((n_pts, 3))
    _hand_points(x, hand, -1, hp)
    rw = _rotation(x, r0)
    pts = np.empty((n_pts, 3))
    for i in range(n_pts):
        for d in range(3):
            pts[i, d] = rw[d, 0] * hp[i, 0] + rw[d, 1] * hp[i, 1] + rw[d, 2] * hp[i, 2] + x[3 + d]
    cam_rot = np.empty((2, 3, 3))
    cam_rot[0] = np.eye(3)
    cam_rot[1] = rot_r
    cam_tr = np.zeros((2, 3))
    cam_tr[1] = tr_r
    uv = np.empty((2, n_pts, 2))
    zz = np.empty((2, n_pts))
    jpr = np.empty((2, n_pts if want_jac else 0, 2, 3))
    for v in range(2):
        _project_points(pts, cams[v], dists[v], cam_rot[v], cam_tr[v], uv[v], zz[v], jpr[v])
    # d(model point)/d(parameter) in 3D, block sparse: per point the 6 wrist parameters
    # (``k`` 0..5: the position exactly, the rotation by forward differences) and the 3
    # angles of the finger that moves it (``k`` 6..8: parameter ``3 f + k``, by forward
    # differences; none for the palm's points, `CapsuleModel.fingers`)
    own = hand.fingers
    n_k = 9 if want_jac else 0
    dp = np.zeros((n_pts, n_k, 3))
    duv = np.zeros((2, n_pts, n_k, 2))
    dz = np.zeros((2, n_pts, n_k))
    if want_jac:
        for i in range(n_pts):
            for d in range(3):
                dp[i, 3 + d, d] = 1.0
        xp = x.copy()
        for j in range(3):
            xp[:] = x
            xp[j] += steps[j]
            rj = _rotation(xp, r0)
            for i in range(n_pts):
                for d in range(3):
                    dp[i, j, d] = (
                        (rj[d, 0] - rw[d, 0]) * hp[i, 0]
                        + (rj[d, 1] - rw[d, 1]) * hp[i, 1]
                        + (rj[d, 2] - rw[d, 2]) * hp[i, 2]
                    ) / steps[j]
        hq = hp.copy()
        for j in range(6, 21):
            xp[:] = x
            xp[j] += steps[j]
            f = (j - 6) // 3
            k = j - 3 * f
            _hand_points(xp, hand, f, hq)
            for i in hand.finger_rows[f]:
                for d in range(3):
                    dp[i, k, d] = (
                        rw[d, 0] * (hq[i, 0] - hp[i, 0])
                        + rw[d, 1] * (hq[i, 1] - hp[i, 1])
                        + rw[d, 2] * (hq[i, 2] - hp[i, 2])
                    ) / steps[j]
        # chain through each point's projection Jacobian
        for v in range(2):
            rz = cam_rot[v, 2]
            for i in range(n_pts):
                if not np.isfinite(uv[v, i, 0]):
                    continue
                jp = jpr[v, i]
                for k in range(9 if own[i] >= 0 else 6):
                    a0, a1, a2 = dp[i, k, 0], dp[i, k, 1], dp[i, k, 2]
                    if a0 == 0.0 and a1 == 0.0 and a2 == 0.0:
                        continue
                    duv[v, i, k, 0] = jp[0, 0] * a0 + jp[0, 1] * a1 + jp[0, 2] * a2
                    duv[v, i, k, 1] = jp[1, 0] * a0 + jp[1, 1] * a1 + jp[1, 2] * a2
                    dz[v, i, k] = rz[0] * a0 + rz[1] * a1 + rz[2] * a2
    if want_jac:
        jac[:, :] = 0.0
    row = 0
    w_in, w_c, margin = weights[0], weights[1], weights[2]
    ins0 = 2 * _N_SEG
    for v in range(2):
        sdf = sdf_l if v == 0 else sdf_r
        ox, oy, osc = origins[v, 0], origins[v, 1], origins[v, 2]
        fl = cams[v, 0]
        for i in range(n_in):
            p = ins0 + i
            z0 = max(zz[v, p], 0.05)
            rp = fl * in_r[i] / z0
            val, gx, gy = _sdf_at(sdf, ox, oy, osc, uv[v, p, 0], uv[v, p, 1])
            r = margin * rp - val
            if r > 0.0:
                res[row] = w_in * r
                if want_jac and np.isfinite(uv[v, p, 0]):
                    f = own[p]
                    for k in range(9 if f >= 0 else 6):
                        drp = -rp / z0 * dz[v, p, k]
                        du, dv = duv[v, p, k, 0], duv[v, p, k, 1]
                        jac[row, k if k < 6 else 3 * f + k] = w_in * (
                            margin * drp - gx * du - gy * dv
                        )
            else:
                res[row] = 0.0
            row += 1
    sx = np.empty(_N_SEG)
    sy = np.empty(_N_SEG)
    sbx = np.empty(_N_SEG)
    sby = np.empty(_N_SEG)
    sinv = np.empty(_N_SEG)
    sra = np.empty(_N_SEG)
    srb = np.empty(_N_SEG)
    sok = np.empty(_N_SEG, np.bool_)
    for v in range(2):
        cont = cont_l if v == 0 else cont_r
        fl = cams[v, 0]
        for s in range(_N_SEG):
            ax, ay = uv[v, 2 * s, 0], uv[v, 2 * s, 1]
            ex, ey = uv[v, 2 * s + 1, 0], uv[v, 2 * s + 1, 1]
            sok[s] = np.isfinite(ax) and np.isfinite(ex)
            sx[s], sy[s] = ax, ay
            sbx[s], sby[s] = ex - ax, ey - ay
            sinv[s] = 1.0 / max(sbx[s] * sbx[s] + sby[s] * sby[s], 1e-9)
            sra[s] = fl * seg_r[s] / max(zz[v, 2 * s], 0.05)
            srb[s] = fl * seg_r[s] / max(zz[v, 2 * s + 1], 0.05)
        for c in range(len(cont)):
            cx, cy = cont[c, 0], cont[c, 1]
            best = 1e30
            bs, bt = -1, 0.0
            for s in range(_N_SEG):
                if not sok[s]:
                    continue
                dx, dy = cx - sx[s], cy - sy[s]
                t = min(max((dx * sbx[s] + dy * sby[s]) * sinv[s], 0.0), 1.0)
                qx, qy = t * sbx[s] - dx, t * sby[s] - dy
                rr = sra[s] + (srb[s] - sra[s]) * t
                # |q| - rr < best  <=>  |q|^2 < (best + rr)^2 (best + rr >= 0)
                lim = best + rr
                if lim > 0.0 and qx * qx + qy * qy >= lim * lim:
                    continue
                dc = np.sqrt(qx * qx + qy * qy) - rr
                if dc < best:
                    best = dc
                    bs, bt = s, t
            if bs < 0:
                res[row] = 1e3
                row += 1
                continue
            res[row] = w_c * best
            if want_jac:
                qx = sx[bs] + bt * sbx[bs] - cx
                qy = sy[bs] + bt * sby[bs] - cy
                dd = max(np.sqrt(qx * qx + qy * qy), 1e-9)
                bnx, bny = qx / dd, qy / dd
                pa, pb = 2 * bs, 2 * bs + 1
                za, zb = max(zz[v, pa], 0.05), max(zz[v, pb], 0.05)
                ra, rb = sra[bs], srb[bs]
                f = own[pa]  # a capsule's two ends move with the same finger
                for k in range(9 if f >= 0 else 6):
                    dax, day = duv[v, pa, k, 0], duv[v, pa, k, 1]
                    dbx, dby = duv[v, pb, k, 0], duv[v, pb, k, 1]
                    dra = -ra / za * dz[v, pa, k]
                    drb = -rb / zb * dz[v, pb, k]
                    g = (1.0 - bt) * (bnx * dax + bny * day) + bt * (bnx * dbx + bny * dby)
                    g -= (1.0 - bt) * dra + bt * drb
                    jac[row, k if k < 6 else 3 * f + k] = w_c * g
            row += 1
    for j in range(21):
        res[row] = (x[j] - prior[j]) * inv_sigma[j]
        if want_jac:
            jac[row, j] = inv_sigma[j]
        row += 1
    for f in range(5):
        for d in range(3):
            res[row] = (pts[n_pts - 5 + f, d] - tips[f, d]) * tips_w[f]
            if want_jac and tips_w[f] > 0.0:
                for k in range(9):
                    jac[row, k if k < 6 else 3 * f + k] = dp[n_pts - 5 + f, k, d] * tips_w[f]
            row += 1


@njit
def _robust_cost(res: np.ndarray, n_sil: int, scale: float) -> float:
    """Sum of the Cauchy loss ``s^2 log(1 + (r/s)^2)`` of the first ``n_sil`` residuals
    (squares when ``scale`` <= 0) plus the squares of the rest."""
    c = 0.0
    for i in range(len(res)):
        r2 = res[i] * res[i]
        if i < n_sil and scale > 0.0:
            c += scale * scale * np.log1p(r2 / (scale * scale))
        else:
            c += r2
    return c


@njit
def _silhouette_costs(
    xs: np.ndarray,
    loss_scale: float,
    terms: FitTerms,
    hand: CapsuleModel,
    cameras: Cameras,
    views: FitViews,
) -> np.ndarray:
    """(B,) robust silhouette cost (see `_robust_cost`, priors and tips left out) of each
    parameter vector in ``xs`` (B, 21)."""
    n_sil = _n_silhouette(hand, views)
    m = n_sil + 21 + 15
    res = np.empty(m)
    jac = np.empty((1, 21))
    out = np.empty(len(xs))
    for b in range(len(xs)):
        _residuals_jacobian(xs[b], terms, hand, cameras, views, False, res, jac)
        out[b] = _robust_cost(res[:n_sil], n_sil, loss_scale)
    return out


__all__ = ["FitTerms", "FitViews", "fit_views"]
