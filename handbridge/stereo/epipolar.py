"""Epipolar geometry of a calibrated pair (thesis eq. 4.16-4.28), vectorised.

With ``X_right = R @ X_left + T`` (OpenCV's stereo convention), the essential matrix is
``E = [T]x R`` so that ``x_R^T E x_L = 0`` for normalised image points, and the
fundamental matrix ``F = K_R^-T E K_L^-1`` gives ``p_R^T F p_L = 0`` for ideal pixels
(eq. 4.26). The epipolar line of a left pixel in the right image is ``l_R = F p_L``
(eq. 4.28); of a right pixel in the left image ``l_L = F^T p_R``. Lines here are scaled
so that ``a^2 + b^2 = 1``: ``l . (u, v, 1)`` is then the signed distance in pixels.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import CalibrationError
from handbridge.stereo.camera import as_points


def skew(v: ArrayLike) -> np.ndarray:
    """(3, 3) cross-product matrix ``[v]x`` with ``[v]x @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def essential_matrix(R: ArrayLike, T: ArrayLike) -> np.ndarray:
    """``E = [T]x R`` (eq. 4.19 with the rotation): ``x_R^T E x_L = 0`` [m]."""
    return skew(T) @ np.asarray(R, dtype=np.float64)


def fundamental_matrix(K_left: ArrayLike, K_right: ArrayLike, E: ArrayLike) -> np.ndarray:
    """``F = K_R^-T E K_L^-1`` (eq. 4.26), scaled to unit Frobenius norm [1/px^2]."""
    F = np.linalg.inv(np.asarray(K_right, dtype=np.float64)).T @ np.asarray(E, dtype=np.float64)
    F = F @ np.linalg.inv(np.asarray(K_left, dtype=np.float64))
    n = np.linalg.norm(F)
    if not n > 0:
        raise CalibrationError("fundamental matrix is zero (zero baseline?)")
    return F / n


def homogeneous(uv: ArrayLike, name: str = "uv") -> np.ndarray:
    """(N, 3) homogeneous points ``(u, v, 1)`` of (N, 2) pixels."""
    p = as_points(uv, 2, name)
    return np.concatenate([p, np.ones((len(p), 1))], axis=1)


def normalize_lines(lines: np.ndarray) -> np.ndarray:
    """Scale (N, 3) lines ``(a, b, c)`` to ``a^2 + b^2 = 1`` (NaN for degenerate lines)."""
    n = np.hypot(lines[:, 0], lines[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        return lines / np.where(n > 0, n, np.nan)[:, None]


def epipolar_lines(F: ArrayLike, uv: ArrayLike) -> np.ndarray:
    """Epipolar lines ``F p`` of (N, 2) pixels, normalised so ``a^2 + b^2 = 1``.

    Pass ``F`` for left pixels -> lines in the right image, ``F.T`` for right pixels ->
    lines in the left image.

    Returns:
        (N, 3) lines; ``lines @ (u, v, 1)`` is the signed distance [px].
    """
    return normalize_lines(homogeneous(uv) @ np.asarray(F, dtype=np.float64).T)


def point_line_distance(lines: ArrayLike, uv: ArrayLike, signed: bool = False) -> np.ndarray:
    """Distance of point i to line i.

    Args:
        lines: (N, 3) lines with ``a^2 + b^2 = 1`` (as `epipolar_lines` returns).
        uv: (N, 2) points [px].
        signed: keep the sign (which side of the line).

    Returns:
        (N,) distances [px].
    """
    L = np.asarray(lines, dtype=np.float64)
    d = np.einsum("ij,ij->i", L, homogeneous(uv))
    return d if signed else np.abs(d)


def point_line_distance_matrix(lines: ArrayLike, uv: ArrayLike) -> np.ndarray:
    """All-pairs distances: (N, 3) lines against (M, 2) points -> (N, M) [px].

    One matrix product; entry (i, j) is the distance of point j to line i.
    """
    L = np.asarray(lines, dtype=np.float64)
    if L.ndim != 2 or L.shape[1] != 3:
        raise CalibrationError(f"lines must have shape (N, 3); got {L.shape}")
    return np.abs(L @ homogeneous(uv).T)


def sampson_distance(F: ArrayLike, uv_left: ArrayLike, uv_right: ArrayLike) -> np.ndarray:
    """First-order geometric (Sampson) error of N correspondences [px].

    The distance by which the pair must move, jointly in both images, to satisfy
    ``p_R^T F p_L = 0`` to first order; symmetric in the two images.

    Returns:
        (N,) distances [px].
    """
    F = np.asarray(F, dtype=np.float64)
    pl, pr = homogeneous(uv_left, "uv_left"), homogeneous(uv_right, "uv_right")
    if len(pl) != len(pr):
        raise CalibrationError(f"{len(pl)} left points but {len(pr)} right points")
    Fl = pl @ F.T  # (N, 3) = F p_L
    Ftr = pr @ F  # (N, 3) = F^T p_R
    c = np.einsum("ij,ij->i", pr, Fl)
    g = Fl[:, 0] ** 2 + Fl[:, 1] ** 2 + Ftr[:, 0] ** 2 + Ftr[:, 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(c) / np.sqrt(g)


def optimal_correction(
    F: ArrayLike, uv_left: ArrayLike, uv_right: ArrayLike, iterations: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Move N pixel pairs the least (sum of squared px) onto the epipolar constraint.

    The optimal triangulation of Hartley & Sturm, solved as in Lindstrom ("Triangulation
    made easy", CVPR 2010): the bilinear constraint is linearised at the current
    estimate and the minimum-norm total correction from the *measured* points solved in
    closed form; the iteration converges quadratically (1e-12 px after 3-4 steps on
    well-posed pairs). All pairs are processed at once.

    Args:
        F: (3, 3) fundamental matrix, ``p_R^T F p_L = 0`` on ideal pixels.
        uv_left: (N, 2) ideal (undistorted) left pixels [px].
        uv_right: (N, 2) ideal right pixels [px].
        iterations: maximum number of linearisation steps.

    Returns:
        ``(uv_left_corrected, uv_right_corrected)``, each (N, 2) [px], with
        ``p_R^T F p_L = 0`` to rounding.
    """
    F = np.asarray(F, dtype=np.float64)
    xl = as_points(uv_left, 2, "uv_left")
    xr = as_points(uv_right, 2, "uv_right")
    if len(xl) != len(xr):
        raise CalibrationError(f"{len(xl)} left points but {len(xr)} right points")
    dl = np.zeros_like(xl)
    dr = np.zeros_like(xr)
    F2 = F[:2, :2]
    for _ in range(max(1, iterations)):
        hl, hr = xl - dl, xr - dr
        # gradients of c = p_R^T F p_L with respect to the right and left pixel
        nr = hl @ F2.T + F[:2, 2]  # (N, 2) = S F p_L
        nl = hr @ F2 + F[2, :2]  # (N, 2) = S F^T p_R
        c = np.einsum("ij,ij->i", hr, nr) + hl @ F[2, :2] + F[2, 2]
        denom = np.einsum("ij,ij->i", nr, nr) + np.einsum("ij,ij->i", nl, nl)
        lam = (c + np.einsum("ij,ij->i", nr, dr) + np.einsum("ij,ij->i", nl, dl)) / denom
        new_dl, new_dr = lam[:, None] * nl, lam[:, None] * nr
        step = np.max(np.abs(new_dl - dl), initial=0.0) + np.max(np.abs(new_dr - dr), initial=0.0)
        dl, dr = new_dl, new_dr
        if not step > 1e-12:  # also stops on NaN
            break
    return xl - dl, xr - dr


__all__ = [
    "epipolar_lines",
    "essential_matrix",
    "fundamental_matrix",
    "homogeneous",
    "normalize_lines",
    "optimal_correction",
    "point_line_distance",
    "point_line_distance_matrix",
    "sampson_distance",
    "skew",
]
