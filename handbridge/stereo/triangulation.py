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
from handbridge.jit import njit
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
    Rm = np.ascontiguousarray(R, dtype=np.float64)
    Tv = np.ascontiguousarray(np.reshape(np.asarray(T, dtype=np.float64), 3))
    return _midpoint_kernel(np.ascontiguousarray(a), np.ascontiguousarray(b), Rm, Tv)


def triangulate_midpoint_pinhole(
    uv_left: np.ndarray,
    uv_right: np.ndarray,
    k_inv_left: np.ndarray,
    k_inv_right: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
) -> np.ndarray:
    """`triangulate_midpoint` of pixels (N, 2) [px] of two cameras without distortion
    (their inverse camera matrices (3, 3)), normalised and triangulated in one compiled
    call: the same bits as normalising them first (`CameraIntrinsics.pixels_to_normalized`).
    Rig ``X_R = R X_L + T`` (R (3, 3), T (3,) [m]); (N, 3) [m], NaN for parallel rays."""
    return _pinhole_midpoint_kernel(
        np.ascontiguousarray(uv_left, dtype=np.float64),
        np.ascontiguousarray(uv_right, dtype=np.float64),
        k_inv_left,
        k_inv_right,
        np.ascontiguousarray(R, dtype=np.float64),
        np.ascontiguousarray(np.reshape(np.asarray(T, dtype=np.float64), 3)),
    )


@njit
def _pinhole_midpoint_kernel(
    uv_l: np.ndarray,
    uv_r: np.ndarray,
    ki_l: np.ndarray,
    ki_r: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
) -> np.ndarray:
    """`_midpoint_kernel` of pixels normalised through ``ki_l`` / ``ki_r`` (3, 3)."""
    n = len(uv_l)
    a = np.empty((n, 2))
    b = np.empty((n, 2))
    for i in range(n):
        a[i, 0] = ki_l[0, 0] * uv_l[i, 0] + ki_l[0, 2]
        a[i, 1] = ki_l[1, 1] * uv_l[i, 1] + ki_l[1, 2]
        b[i, 0] = ki_r[0, 0] * uv_r[i, 0] + ki_r[0, 2]
        b[i, 1] = ki_r[1, 1] * uv_r[i, 1] + ki_r[1, 2]
    return _midpoint_kernel(a, b, R, T)


@njit
def _midpoint_kernel(a: np.ndarray, b: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Midpoints (N, 3) [m] of the common perpendiculars of the rays through normalised
    left points ``a`` (N, 2) and right points ``b`` (N, 2); rig ``X_R = R X_L + T``.

    Left ray s dL from the left centre, right ray C + t dR with C = -R^T T and
    dR = R^T (x, y, 1); s and t solve the 2x2 normal equations. NaN for parallel rays.
    """
    n = len(a)
    out = np.empty((n, 3))
    c0 = -(R[0, 0] * T[0] + R[1, 0] * T[1] + R[2, 0] * T[2])  # right centre, left frame
    c1 = -(R[0, 1] * T[0] + R[1, 1] * T[1] + R[2, 1] * T[2])
    c2 = -(R[0, 2] * T[0] + R[1, 2] * T[1] + R[2, 2] * T[2])
    for i in range(n):
        l0, l1 = a[i, 0], a[i, 1]
        bx, by = b[i, 0], b[i, 1]
        r0 = bx * R[0, 0] + by * R[1, 0] + R[2, 0]
        r1 = bx * R[0, 1] + by * R[1, 1] + R[2, 1]
        r2 = bx * R[0, 2] + by * R[1, 2] + R[2, 2]
        aa = l0 * l0 + l1 * l1 + 1.0
        bb = l0 * r0 + l1 * r1 + r2
        cc = r0 * r0 + r1 * r1 + r2 * r2
        dd = l0 * c0 + l1 * c1 + c2
        ee = r0 * c0 + r1 * c1 + r2 * c2
        det = bb * bb - aa * cc
        if not abs(det) > 1e-18 * aa * cc:
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan
            continue
        s = (bb * ee - cc * dd) / det
        t = (aa * ee - bb * dd) / det
        out[i, 0] = 0.5 * (s * l0 + c0 + t * r0)
        out[i, 1] = 0.5 * (s * l1 + c1 + t * r1)
        out[i, 2] = 0.5 * (s + c2 + t * r2)
    return out


__all__ = [
    "TRIANGULATION_METHODS",
    "TriangulationMethod",
    "check_method",
    "triangulate_linear",
    "triangulate_midpoint",
    "triangulate_midpoint_pinhole",
]
