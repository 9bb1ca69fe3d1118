"""Rigid fits of the palm: least-squares rotation + translation (Kabsch), batched."""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import ArrayLike

_POLAR_MAX_ITER: Final = 30


def _cofactor(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cofactor matrices and determinants of (N, 3, 3) matrices (rows r0, r1, r2)."""
    r0, r1, r2 = x[:, 0], x[:, 1], x[:, 2]
    cof = np.stack([np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)], axis=1)
    det = np.einsum("ni,ni->n", r0, cof[:, 0])
    return cof, det


def polar_rotation(matrices: ArrayLike) -> np.ndarray:
    """The orthogonal polar factor ``U V^T`` of (N, 3, 3) matrices ``U S V^T``.

    Scaled Newton iteration ``X <- (g X + X^-T / g) / 2`` (Higham 1986), vectorised over
    the batch; converges quadratically to the nearest orthogonal matrix. Entries that are
    singular or mirror-imaged (det <= 0), whose proper nearest rotation is not the polar
    factor, are left to an SVD (`fit_rigid_batch` handles them).

    Returns:
        (N, 3, 3) the polar factors; rows with det <= 0 are NaN.
    """
    x = np.array(matrices, dtype=np.float64)
    _, det0 = _cofactor(x)
    good = det0 > 0.0
    x[~good] = np.nan
    active = np.flatnonzero(good)
    for _ in range(_POLAR_MAX_ITER):
        if active.size == 0:
            break
        xa = x[active]
        cof, det = _cofactor(xa)
        inv_t = cof / det[:, None, None]  # X^-T
        g = np.sqrt(np.sqrt(np.sum(inv_t**2, axis=(1, 2)) / np.sum(xa**2, axis=(1, 2))))
        xn = 0.5 * (g[:, None, None] * xa + inv_t / g[:, None, None])
        change = np.max(np.abs(xn - xa), axis=(1, 2))
        x[active] = xn
        active = active[change > 1e-15]
    return x


def fit_rigid_batch(
    model_points: ArrayLike, observed: ArrayLike, weights: ArrayLike | None = None
) -> np.ndarray:
    """The rigid transforms that best map model points onto observed ones (Kabsch).

    Minimises ``sum_i w_i |R m_i + t - o_i|^2`` per batch entry with a proper rotation:
    the rotation is the polar factor of the cross-covariance (`polar_rotation`), or the
    SVD solution with the reflection fixed where that factor would not be proper.

    Args:
        model_points: (M, 3) points [m] in the model frame.
        observed: (N, M, 3) the same points observed [m] in the reference frame.
        weights: optional (M,) non-negative weights (default all 1).

    Returns:
        (N, 4, 4) ``model_to_ref`` transforms.
    """
    m = np.asarray(model_points, dtype=np.float64)
    o = np.asarray(observed, dtype=np.float64)
    w = np.ones(m.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / np.sum(w)
    m_c = w @ m  # (3,)
    o_c = np.einsum("m,nmi->ni", w, o)  # (N, 3)
    dm = (m - m_c) * w[:, None]
    do = o - o_c[:, None, :]
    # H^T = sum_i w_i (o_i - o_c)(m_i - m_c)^T, whose polar factor is R.
    ht = np.matmul(do.transpose(0, 2, 1), dm)  # (N, 3, 3)
    r = polar_rotation(ht)
    bad = np.flatnonzero(~np.isfinite(r[:, 0, 0]))
    if bad.size:
        u, _, vt = np.linalg.svd(ht[bad])
        d = np.sign(np.linalg.det(np.matmul(u, vt)))
        d = np.where(d == 0.0, 1.0, d)
        u[:, :, 2] *= d[:, None]
        r[bad] = np.matmul(u, vt)
    out = np.zeros((o.shape[0], 4, 4))
    out[:, :3, :3] = r
    out[:, :3, 3] = o_c - np.einsum("nij,j->ni", r, m_c)
    out[:, 3, 3] = 1.0
    return out


__all__ = ["fit_rigid_batch", "polar_rotation"]
