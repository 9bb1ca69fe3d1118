"""The 3D direction of a line seen in both views, from the planes its images span.

A finger's axis images as a line in each view (through the tip circle's centre, along
the tip's 2D direction). Back-projected, each image line spans a plane through that
camera's centre that holds the 3D axis, so the axis direction is the cross product of
the two planes' normals: exact for any finger pose, unlike triangulating a point taken
some pixels back along each view's line (those two points are the images of one 3D
point only when the finger lies parallel to the image planes).

Where the planes are nearly parallel (the finger lies near an epipolar plane, so both
views see it along their epipolar lines) their crossing is ill-conditioned; there
`axis_directions` keeps the caller's fallback direction and says so.

Between two cameras without distortion (the rendered rigs') the crossing runs as compiled
kernels (`_pinhole_normals`, `_crossing`, `_signed_axes`) around numpy's matrix products,
giving the same bits as the numpy path (`_axis_directions_numpy`, kept for distorting
lenses and as their reference twin): a tip's link costs ~0.5 ms less.

Units: pixels, radians; directions in the left camera frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.jit import njit
from handbridge.stereo.camera import CameraIntrinsics
from handbridge.stereo.rig import StereoRig


class AxisDirections(NamedTuple):
    """The 3D directions of lines seen in both views.

    Attributes:
        direction: (K, 3) unit directions, left camera frame, pointing the way the two
            image directions point (the fallback's where not ``crossed``).
        crossed: (K,) bool taken from the planes' crossing (False: the fallback, the
            planes meet at less than the minimum angle or an input is not finite).
        angle: (K,) [rad] the angle between the two back-projected planes.
    """

    direction: np.ndarray
    crossed: np.ndarray
    angle: np.ndarray


def line_plane_normals(camera: CameraIntrinsics, uv: ArrayLike, direction: ArrayLike) -> np.ndarray:
    """(K, 3) unit normals, in ``camera``'s frame, of the planes through its centre that
    image as the lines through pixels ``uv`` (K, 2) [px] along ``direction`` (K, 2)."""
    p = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(direction, dtype=np.float64).reshape(-1, 2)
    # a second point a few pixels along the line (distortion bends long lines; the
    # tangent plane at the circle centre is what the axis direction there needs)
    step = 5.0 / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    rays = camera.rays(np.vstack([p, p + d * step]))
    n = np.cross(rays[: len(p)], rays[len(p) :])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


class PinholeLines(NamedTuple):
    """One view's image lines, for the compiled kernels (a camera without distortion).

    Attributes:
        uv: (K, 2) [px] a pixel on each line (finite).
        direction: (K, 2) each line's image direction (finite, need not be unit).
        intrinsics: (6,) the camera's ``1/fx, -cx/fx, 1/fy, -cy/fy, fx, fy`` [1/px,
            1, 1/px, 1, px, px] (its ``K_inv`` entries and focal lengths).
    """

    uv: np.ndarray
    direction: np.ndarray
    intrinsics: np.ndarray


def pinhole_lines(camera: CameraIntrinsics, uv: np.ndarray, direction: np.ndarray) -> PinholeLines:
    """``camera``'s lines through ``uv`` along ``direction`` (each (K, 2), finite) for
    the kernels; the camera must have no distortion."""
    ki = camera.K_inv
    intr = np.array([ki[0, 0], ki[0, 2], ki[1, 1], ki[1, 2], camera.fx, camera.fy])
    return PinholeLines(np.ascontiguousarray(uv), np.ascontiguousarray(direction), intr)


@njit
def _pinhole_normals(lines: PinholeLines) -> tuple[np.ndarray, np.ndarray]:
    """`line_plane_normals` of a camera without distortion: ((K, 3) unit plane normals,
    (K, 2) the normalised coordinates of ``lines.uv``), the numpy path's operations in
    its order."""
    p, d, c = lines.uv, lines.direction, lines.intrinsics
    k = len(p)
    normal = np.empty((k, 3))
    xy = np.empty((k, 2))
    for i in range(k):
        dn = np.sqrt(d[i, 0] * d[i, 0] + d[i, 1] * d[i, 1])
        step = 5.0 / (dn if dn > 1e-12 else 1e-12)
        x0 = c[0] * p[i, 0] + c[1]
        y0 = c[2] * p[i, 1] + c[3]
        x1 = c[0] * (p[i, 0] + d[i, 0] * step) + c[1]
        y1 = c[2] * (p[i, 1] + d[i, 1] * step) + c[3]
        xy[i, 0], xy[i, 1] = x0, y0
        n0 = np.sqrt(x0 * x0 + y0 * y0 + 1.0)
        n1 = np.sqrt(x1 * x1 + y1 * y1 + 1.0)
        a0, a1, a2 = x0 / n0, y0 / n0, 1.0 / n0  # the rays, unit
        b0, b1, b2 = x1 / n1, y1 / n1, 1.0 / n1
        m0 = a1 * b2 - a2 * b1
        m1 = a2 * b0 - a0 * b2
        m2 = a0 * b1 - a1 * b0
        mn = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        mn = mn if mn > 1e-300 else 1e-300
        normal[i, 0], normal[i, 1], normal[i, 2] = m0 / mn, m1 / mn, m2 / mn
    return normal, xy


@njit
def _crossing(n_left: np.ndarray, n_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((K, 3) unit crossing directions of the planes of normals ``n_left`` and
    ``n_right`` (K, 3), both in the left frame; (K,) the sines of their angles)."""
    k = len(n_left)
    axis = np.empty((k, 3))
    sin = np.empty(k)
    for i in range(k):
        a0, a1, a2 = n_left[i, 0], n_left[i, 1], n_left[i, 2]
        b0, b1, b2 = n_right[i, 0], n_right[i, 1], n_right[i, 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        s = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        sin[i] = s
        s = s if s > 1e-300 else 1e-300
        axis[i, 0], axis[i, 1], axis[i, 2] = c0 / s, c1 / s, c2 / s
    return axis, sin


@njit
def _vote(a: np.ndarray, xy: np.ndarray, lines: PinholeLines, i: int) -> float:
    """The cosine between view ``lines``' image direction ``i`` and the image motion
    of a step along axis ``a`` (3,) (that view's frame) from normalised point xy[i]."""
    c, d = lines.intrinsics, lines.direction
    i0 = (a[0] - xy[i, 0] * a[2]) * c[4]
    i1 = (a[1] - xy[i, 1] * a[2]) * c[5]
    ni = np.sqrt(i0 * i0 + i1 * i1)
    nd = np.sqrt(d[i, 0] * d[i, 0] + d[i, 1] * d[i, 1])
    den = ni * nd
    return (i0 * d[i, 0] + i1 * d[i, 1]) / (den if den > 1e-300 else 1e-300)


@njit
def _signed_axes(
    axis: np.ndarray,
    axis_right: np.ndarray,
    xy_left: np.ndarray,
    xy_right: np.ndarray,
    left: PinholeLines,
    right: PinholeLines,
) -> np.ndarray:
    """(K, 3) ``axis`` (left frame; ``axis_right`` the same in the right frame) turned
    to point the way both views' image directions vote."""
    out = axis.copy()
    for i in range(len(axis)):
        votes = 0.0 + _vote(axis[i], xy_left, left, i)
        votes += _vote(axis_right[i], xy_right, right, i)
        if votes < 0.0:
            out[i, 0], out[i, 1], out[i, 2] = -axis[i, 0], -axis[i, 1], -axis[i, 2]
    return out


def axis_directions(
    rig: StereoRig,
    uv_left: ArrayLike,
    direction_left: ArrayLike,
    uv_right: ArrayLike,
    direction_right: ArrayLike,
    fallback: ArrayLike,
    min_angle: float,
) -> AxisDirections:
    """The 3D directions of lines seen through ``uv_left`` along ``direction_left`` in
    the left image and through ``uv_right`` along ``direction_right`` in the right
    (each (K, 2) [px] and (K, 2)), the cross product of their back-projected planes'
    normals, signed to point the way both image directions point (at the left pixel's
    ray); ``fallback`` (K, 3) where the planes meet at less than ``min_angle`` [rad].
    """
    pl = np.asarray(uv_left, dtype=np.float64).reshape(-1, 2)
    dl = np.asarray(direction_left, dtype=np.float64).reshape(-1, 2)
    pr = np.asarray(uv_right, dtype=np.float64).reshape(-1, 2)
    dr = np.asarray(direction_right, dtype=np.float64).reshape(-1, 2)
    fb = np.asarray(fallback, dtype=np.float64).reshape(-1, 3)
    k = len(pl)
    if k == 0:
        return AxisDirections(np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0))
    finite: np.ndarray = np.asarray(
        np.isfinite(pl).all(1) & np.isfinite(dl).all(1) & np.isfinite(pr).all(1)
        & np.isfinite(dr).all(1)
    )  # fmt: skip
    pl, dl = np.where(finite[:, None], pl, 0.0), np.where(finite[:, None], dl, 1.0)
    pr, dr = np.where(finite[:, None], pr, 0.0), np.where(finite[:, None], dr, 1.0)
    if not (rig.left.has_distortion or rig.right.has_distortion):
        return _pinhole_directions(rig, pl, dl, pr, dr, fb, finite, min_angle)
    return _axis_directions_numpy(rig, pl, dl, pr, dr, fb, finite, min_angle)


def _pinhole_directions(
    rig: StereoRig,
    pl: np.ndarray,
    dl: np.ndarray,
    pr: np.ndarray,
    dr: np.ndarray,
    fb: np.ndarray,
    finite: np.ndarray,
    min_angle: float,
) -> AxisDirections:
    """`axis_directions` of finite-filled inputs between cameras without distortion:
    the compiled kernels, the same bits as `_axis_directions_numpy`."""
    left = pinhole_lines(rig.left, pl, dl)
    right = pinhole_lines(rig.right, pr, dr)
    n_left, xy_left = _pinhole_normals(left)
    n_right, xy_right = _pinhole_normals(right)
    R = np.asarray(rig.R)
    axis, sin = _crossing(n_left, n_right @ R)  # R^T n, as rows
    angle = np.arcsin(np.clip(sin, 0.0, 1.0))
    axis = _signed_axes(axis, axis @ R.T, xy_left, xy_right, left, right)
    crossed = finite & (angle >= min_angle) & np.isfinite(axis).all(1)
    out = np.where(crossed[:, None], axis, fb)
    return AxisDirections(out, crossed, np.where(finite, angle, 0.0))


def _axis_directions_numpy(
    rig: StereoRig,
    pl: np.ndarray,
    dl: np.ndarray,
    pr: np.ndarray,
    dr: np.ndarray,
    fb: np.ndarray,
    finite: np.ndarray,
    min_angle: float,
) -> AxisDirections:
    """`axis_directions` of finite-filled inputs in numpy (any lens; the kernels'
    reference twin)."""
    k = len(pl)
    n_left = line_plane_normals(rig.left, pl, dl)
    n_right = line_plane_normals(rig.right, pr, dr) @ np.asarray(rig.R)  # R^T n, as rows
    axis = np.cross(n_left, n_right)
    sin = np.linalg.norm(axis, axis=1)
    angle = np.arcsin(np.clip(sin, 0.0, 1.0))
    axis = axis / np.maximum(sin[:, None], 1e-300)
    # sign: a small step along the axis from a point on the left ray moves that point's
    # image along +direction in each view (the first-order image motion of a step a
    # from a point at normalized (x, y) is proportional to (a_x - x a_z, a_y - y a_z))
    votes = np.zeros(k)
    for cam, p, d, rot in ((rig.left, pl, dl, None), (rig.right, pr, dr, rig.R)):
        xy = cam.pixels_to_normalized(p)
        a = axis if rot is None else axis @ np.asarray(rot).T
        img = a[:, :2] - xy * a[:, 2:3]
        img = img * np.array([cam.fx, cam.fy])
        votes += np.sum(img * d, axis=1) / np.maximum(
            np.linalg.norm(img, axis=1) * np.linalg.norm(d, axis=1), 1e-300
        )
    axis = np.where((votes < 0.0)[:, None], -axis, axis)
    crossed = finite & (angle >= min_angle) & np.isfinite(axis).all(1)
    out = np.where(crossed[:, None], axis, fb)
    return AxisDirections(out, crossed, np.where(finite, angle, 0.0))


__all__ = [
    "AxisDirections",
    "PinholeLines",
    "axis_directions",
    "line_plane_normals",
    "pinhole_lines",
]
