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

Units: pixels, radians; directions in the left camera frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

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


__all__ = ["AxisDirections", "axis_directions", "line_plane_normals"]
