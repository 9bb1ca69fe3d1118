"""Two-view triangulation of N points at once, on normalised image coordinates.

The rig convention is ``X_right = R @ X_left + T``; results are in the left camera frame
[m]. Inputs are normalised ideal coordinates ``(X/Z, Y/Z)`` (undistorted, ``K^-1``
applied); `StereoRig.triangulate` does that conversion from pixels.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError, choices
from handbridge.stereo.camera import as_points

TriangulationMethod = Literal["optimal", "linear", "midpoint"]
"""``optimal``: Hartley-Sturm optimal correction (Lindstrom's iteration) of the pixels,
then the exact ray intersection; ``linear``: the DLT equations solved in least squares;
``midpoint``: middle of the shortest segment between the two viewing rays."""

TRIANGULATION_METHODS: tuple[str, ...] = ("optimal", "linear", "midpoint")


def check_method(method: str) -> TriangulationMethod:
    """``method`` if it is a `TriangulationMethod`, else a `CalibrationError`."""
    if method not in TRIANGULATION_METHODS:
        raise CalibrationError(
            f"unknown triangulation method {method!r}; valid: {choices(TRIANGULATION_METHODS)}"
        )
    return method  # type: ignore[return-value]


def _pair(xl: ArrayLike, xr: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    a = as_points(xl, 2, "left points")
    b = as_points(xr, 2, "right points")
    if len(a) != len(b):
        raise CalibrationError(f"{len(a)} left points but {len(b)} right points")
    return a, b


def triangulate_linear(xl: ArrayLike, xr: ArrayLike, R: ArrayLike, T: ArrayLike) -> np.ndarray:
    """Linear (DLT) triangulation with ``P_L = [I|0]``, ``P_R = [R|T]``.

    Each pair gives the four DLT equations ``x P3 - P1 = 0``, ``y P3 - P2 = 0`` per
    view; with the point's last coordinate fixed to 1 (Hartley & Zisserman's
    inhomogeneous linear method, exact for noise-free data) their least-squares
    solution is one 3x3 normal system per point, solved in closed form for all points
    at once (much faster than a batched SVD).

    Args:
        xl: (N, 2) normalised left coordinates [1].
        xr: (N, 2) normalised right coordinates [1].
        R: (3, 3) rotation left -> right.
        T: (3,) translation left -> right [m].

    Returns:
        (N, 3) points in the left camera frame [m]; NaN for parallel rays (points at
        infinity).
    """
    a, b = _pair(xl, xr)
    P = np.concatenate([np.asarray(R, dtype=np.float64), np.reshape(T, (3, 1))], axis=1)
    n = len(a)
    A = np.zeros((n, 4, 4))  # rows: the four equations, columns: X, Y, Z, 1
    A[:, 0, 0] = -1.0
    A[:, 0, 2] = a[:, 0]
    A[:, 1, 1] = -1.0
    A[:, 1, 2] = a[:, 1]
    A[:, 2] = b[:, 0:1] * P[2] - P[0]
    A[:, 3] = b[:, 1:2] * P[2] - P[1]
    M = np.einsum("nki,nkj->nij", A[:, :, :3], A[:, :, :3])  # (N, 3, 3) normal matrix
    rhs = -np.einsum("nki,nk->ni", A[:, :, :3], A[:, :, 3])  # (N, 3)
    # closed-form 3x3 solve (Cramer via the adjugate)
    c0 = np.cross(M[:, 1], M[:, 2])
    c1 = np.cross(M[:, 2], M[:, 0])
    c2 = np.cross(M[:, 0], M[:, 1])
    det = np.einsum("ni,ni->n", M[:, 0], c0)
    scale = np.einsum("nij,nij->n", M, M) ** 1.5
    with np.errstate(divide="ignore", invalid="ignore"):
        det = np.where(np.abs(det) > 1e-14 * scale, det, np.nan)
        adj = np.stack([c0, c1, c2], axis=2)  # inverse = adj / det (M symmetric)
        return np.einsum("nij,nj->ni", adj, rhs) / det[:, None]


def triangulate_midpoint(xl: ArrayLike, xr: ArrayLike, R: ArrayLike, T: ArrayLike) -> np.ndarray:
    """Middle of the shortest segment between the two viewing rays.

    For rays that intersect (e.g. after `optimal_correction`) this is the intersection.

    Args:
        xl: (N, 2) normalised left coordinates [1].
        xr: (N, 2) normalised right coordinates [1].
        R: (3, 3) rotation left -> right.
        T: (3,) translation left -> right [m].

    Returns:
        (N, 3) points in the left camera frame [m]; NaN for parallel rays.
    """
    a, b = _pair(xl, xr)
    Rm = np.asarray(R, dtype=np.float64)
    C = -Rm.T @ np.reshape(np.asarray(T, dtype=np.float64), 3)  # right centre, left frame
    dL = np.concatenate([a, np.ones((len(a), 1))], axis=1)
    dR = np.concatenate([b, np.ones((len(b), 1))], axis=1) @ Rm  # rows: R^T (x, y, 1)
    aa = np.einsum("ij,ij->i", dL, dL)
    bb = np.einsum("ij,ij->i", dL, dR)
    cc = np.einsum("ij,ij->i", dR, dR)
    dd = dL @ C
    ee = dR @ C
    det = bb * bb - aa * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        det = np.where(np.abs(det) > 1e-18 * aa * cc, det, np.nan)
        s = (bb * ee - cc * dd) / det
        t = (aa * ee - bb * dd) / det
    return 0.5 * (s[:, None] * dL + C + t[:, None] * dR)


__all__ = [
    "TRIANGULATION_METHODS",
    "TriangulationMethod",
    "check_method",
    "triangulate_linear",
    "triangulate_midpoint",
]
