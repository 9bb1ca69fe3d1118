"""Rigid fits of the palm: least-squares rotation + translation (Kabsch), batched."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def fit_rigid_batch(
    model_points: ArrayLike, observed: ArrayLike, weights: ArrayLike | None = None
) -> np.ndarray:
    """The rigid transforms that best map model points onto observed ones (Kabsch).

    Minimises ``sum_i w_i |R m_i + t - o_i|^2`` per batch entry with a proper rotation.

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
    dm = m - m_c
    do = o - o_c[:, None, :]
    h = np.einsum("m,mi,nmj->nij", w, dm, do)  # (N, 3, 3) cross-covariance
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.matmul(vt.transpose(0, 2, 1), u.transpose(0, 2, 1))))
    d = np.where(d == 0.0, 1.0, d)
    fix = np.ones((o.shape[0], 3))
    fix[:, 2] = d
    r = np.matmul(vt.transpose(0, 2, 1) * fix[:, None, :], u.transpose(0, 2, 1))
    out = np.zeros((o.shape[0], 4, 4))
    out[:, :3, :3] = r
    out[:, :3, 3] = o_c - np.einsum("nij,j->ni", r, m_c)
    out[:, 3, 3] = 1.0
    return out


__all__ = ["fit_rigid_batch"]
