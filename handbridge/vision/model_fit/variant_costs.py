"""The silhouette costs of finger variants of one fit, compiled (`_finger_variant_costs`):
the finger search's batch (`SilhouetteFitter._finger_search`) without re-evaluating
what the variants share.

A finger variant changes the free angles of one finger and nothing else, so only that
finger's three capsules, their inside samples and its tip move: every other inside
residual is the base fit's, and a contour point's distance to the capsules of the other
fingers and the palm is the base's too. The kernel evaluates the base once, keeps per
contour point its nearest distance to each finger's capsules and to the palm's, and per
variant projects only the changed finger: the same costs as `_silhouette_costs` on the
same vectors (the same residuals in the same order), at a fraction of the work.
Units: pixels for the silhouette terms, as in `residuals`.
"""

from __future__ import annotations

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
from handbridge.vision.model_fit.residuals import FitTerms, FitViews, _robust_cost
from handbridge.vision.model_fit.silhouette import _sdf_at

_GROUPS = 6
"""Capsule groups of the contour term: the five fingers (three capsules each, thumb
first) and the palm with the thenar (the rest)."""


@njit
def _to_left(
    hp: np.ndarray, rows: np.ndarray, rw: np.ndarray, x: np.ndarray, out: np.ndarray
) -> None:
    """Hand-frame points ``hp`` of ``rows`` into the left camera frame (``rw``, ``x[3:6]``),
    written in place in ``out`` (the same arithmetic as `_residuals_jacobian`)."""
    for i in rows:
        for d in range(3):
            out[i, d] = rw[d, 0] * hp[i, 0] + rw[d, 1] * hp[i, 1] + rw[d, 2] * hp[i, 2] + x[3 + d]


@njit
def _segment_row(
    uv: np.ndarray, zz: np.ndarray, fl: float, seg_r: np.ndarray, s: int, out: np.ndarray
) -> None:
    """Capsule ``s``'s projected segment in one view (pixels ``uv``, depths ``zz`` of
    the model points, focal length ``fl`` [px]) written in ``out`` (8,): finite (1.0 or
    0.0), start (x, y), direction (x, y) [px], 1 / squared length, end radii [px] (as
    `_residuals_jacobian`)."""
    ax, ay = uv[2 * s, 0], uv[2 * s, 1]
    ex, ey = uv[2 * s + 1, 0], uv[2 * s + 1, 1]
    out[0] = 1.0 if np.isfinite(ax) and np.isfinite(ex) else 0.0
    out[1], out[2] = ax, ay
    out[3], out[4] = ex - ax, ey - ay
    out[5] = 1.0 / max(out[3] * out[3] + out[4] * out[4], 1e-9)
    out[6] = fl * seg_r[s] / max(zz[2 * s], 0.05)
    out[7] = fl * seg_r[s] / max(zz[2 * s + 1], 0.05)


@njit
def _nearest(
    cx: float, cy: float, segs: np.ndarray, s0: int, s1: int, best: float
) -> float:  # fmt: skip
    """The least signed distance [px] of point (cx, cy) to capsules ``s0..s1-1`` of
    ``segs`` (rows of `_segment_row`, finite flag first), below ``best``
    (returned unchanged where none is nearer)."""
    for s in range(s0, s1):
        if segs[s, 0] == 0.0:
            continue
        sx, sy, sbx, sby = segs[s, 1], segs[s, 2], segs[s, 3], segs[s, 4]
        sinv, sra, srb = segs[s, 5], segs[s, 6], segs[s, 7]
        dx, dy = cx - sx, cy - sy
        t = min(max((dx * sbx + dy * sby) * sinv, 0.0), 1.0)
        qx, qy = t * sbx - dx, t * sby - dy
        rr = sra + (srb - sra) * t
        lim = best + rr
        if lim > 0.0 and qx * qx + qy * qy >= lim * lim:
            continue
        dc = np.sqrt(qx * qx + qy * qy) - rr
        if dc < best:
            best = dc
    return best


@njit
def _view_segments(uv: np.ndarray, zz: np.ndarray, fl: float, seg_r: np.ndarray) -> np.ndarray:
    """(S, 8) every capsule's `_segment_row` in one view (flag 1.0 / 0.0 first)."""
    out = np.empty((_N_SEG, 8))
    for s in range(_N_SEG):
        _segment_row(uv, zz, fl, seg_r, s, out[s])
    return out


@njit
def _inside(
    sdf: np.ndarray, origin: np.ndarray, fl: float, r: float, uv: np.ndarray, z: float,
    weights: np.ndarray,
) -> float:  # fmt: skip
    """One inside residual [px] (as `_residuals_jacobian`): ``weights[0] * max(weights[2]
    * projected radius - sdf, 0)`` at the projected sample ``uv`` (2,) of depth ``z`` [m]
    and radius ``r`` [m] (focal length ``fl`` [px], the view's ``origin`` (3,))."""
    rp = fl * r / max(z, 0.05)
    val, _, _ = _sdf_at(sdf, origin[0], origin[1], origin[2], uv[0], uv[1])
    d = weights[2] * rp - val
    return weights[0] * d if d > 0.0 else 0.0


@njit
def _finger_variant_costs(
    x: np.ndarray,
    xs: np.ndarray,
    fingers: np.ndarray,
    loss_scale: float,
    terms: FitTerms,
    hand: CapsuleModel,
    cameras: Cameras,
    views: FitViews,
) -> np.ndarray:
    """(B,) robust silhouette cost of each variant ``xs`` (B, 21) of the base ``x``
    (21,): variant ``b`` differs from ``x`` only in the free angles of finger
    ``fingers[b]`` (0..4, thumb first); -1 marks the base itself. The same values as
    `_silhouette_costs` (``terms``' ``r0`` and ``weights`` are read)."""
    r0, weights = terms.r0, terms.weights
    cams, dists, rot_r, tr_r = cameras
    sdf_l, sdf_r, origins, cont_l, cont_r = views
    in_r, seg_r, u = hand.in_r, hand.seg_r, hand.u
    n_in = len(in_r)
    n_u = len(u)
    n_pts = 2 * _N_SEG + n_in + 5
    w_c = weights[1]
    ins0 = 2 * _N_SEG
    conts = (cont_l, cont_r)
    n_sil = 2 * n_in + len(cont_l) + len(cont_r)
    cam_rot = np.empty((2, 3, 3))
    cam_rot[0] = np.eye(3)
    cam_rot[1] = rot_r
    cam_tr = np.zeros((2, 3))
    cam_tr[1] = tr_r
    no_jac = np.empty((0, 2, 3))
    # the base: every point, every residual, each contour point's nearest distance per
    # capsule group
    rw = _rotation(x, r0)
    hp = np.empty((n_pts, 3))
    _hand_points(x, hand, -1, hp)
    pts = np.empty((n_pts, 3))
    _to_left(hp, np.arange(n_pts), rw, x, pts)
    uv = np.empty((2, n_pts, 2))
    zz = np.empty((2, n_pts))
    for v in range(2):
        _project_points(pts, cams[v], dists[v], cam_rot[v], cam_tr[v], uv[v], zz[v], no_jac)
    res0 = np.empty(n_sil)
    row = 0
    for v in range(2):
        sdf = sdf_l if v == 0 else sdf_r
        for i in range(n_in):
            p = ins0 + i
            res0[row] = _inside(sdf, origins[v], cams[v, 0], in_r[i], uv[v, p], zz[v, p], weights)
            row += 1
    segs = (_view_segments(uv[0], zz[0], cams[0, 0], seg_r),
            _view_segments(uv[1], zz[1], cams[1, 0], seg_r))  # fmt: skip
    c_off = (2 * n_in, 2 * n_in + len(cont_l))
    gmin = (np.full((len(cont_l), _GROUPS), 1e30), np.full((len(cont_r), _GROUPS), 1e30))
    for v in range(2):
        cont = conts[v]
        for c in range(len(cont)):
            for g in range(_GROUPS):
                s0 = 3 * g
                s1 = 3 * g + 3 if g < 5 else _N_SEG
                gmin[v][c, g] = _nearest(cont[c, 0], cont[c, 1], segs[v], s0, s1, 1e30)
    # per finger: each contour point's nearest distance to the capsules of the rest
    rest = (np.empty((len(cont_l), 5)), np.empty((len(cont_r), 5)))
    for v in range(2):
        for c in range(len(conts[v])):
            for f in range(5):
                b = 1e30
                for g in range(_GROUPS):
                    if g != f and gmin[v][c, g] < b:
                        b = gmin[v][c, g]
                rest[v][c, f] = b
    for v in range(2):
        for c in range(len(conts[v])):
            b = 1e30
            for g in range(_GROUPS):
                if gmin[v][c, g] < b:
                    b = gmin[v][c, g]
            res0[c_off[v] + c] = w_c * b if b < 1e30 else 1e3
    out = np.empty(len(xs))
    res = np.empty(n_sil)
    hq = hp.copy()
    pq = pts.copy()
    uq = np.empty((2, n_pts, 2))
    zq = np.empty((2, n_pts))
    fsegs = np.empty((_N_SEG, 8))
    for b in range(len(xs)):
        f = fingers[b]
        if f < 0:
            out[b] = _robust_cost(res0, n_sil, loss_scale)
            continue
        rows = hand.finger_rows[f]
        _hand_points(xs[b], hand, f, hq)
        _to_left(hq, rows, rw, x, pq)
        sub = np.empty((len(rows), 3))
        for k in range(len(rows)):
            sub[k] = pq[rows[k]]
        res[:] = res0
        for v in range(2):
            uk = np.empty((len(rows), 2))
            zk = np.empty(len(rows))
            _project_points(sub, cams[v], dists[v], cam_rot[v], cam_tr[v], uk, zk, no_jac)
            for k in range(len(rows)):
                uq[v, rows[k]] = uk[k]
                zq[v, rows[k]] = zk[k]
            sdf = sdf_l if v == 0 else sdf_r
            for j in range(3):
                s = 3 * f + j
                for i in range(s * n_u, (s + 1) * n_u):
                    p = ins0 + i
                    res[v * n_in + i] = _inside(
                        sdf, origins[v], cams[v, 0], in_r[i], uq[v, p], zq[v, p], weights
                    )
                _segment_row(uq[v], zq[v], cams[v, 0], seg_r, s, fsegs[s])
            cont = conts[v]
            for c in range(len(cont)):
                best = _nearest(cont[c, 0], cont[c, 1], fsegs, 3 * f, 3 * f + 3, rest[v][c, f])
                res[c_off[v] + c] = w_c * best if best < 1e30 else 1e3
        out[b] = _robust_cost(res, n_sil, loss_scale)
    return out


__all__: list[str] = []
