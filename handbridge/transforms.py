"""Rotations and rigid transforms: the one module for them (numpy only, ground floor).

Conventions (the README's): a transform named ``a_to_b`` is a (4, 4) matrix mapping
coordinates in frame ``a`` to frame ``b``; rotations are (3, 3) matrices acting on column
vectors; quaternions are scalar-first ``(w, x, y, z)``, as in MuJoCo; rotation vectors
are axis * angle [rad]; angles are radians unless a name says ``_deg``. Functions are
named ``<out>_from_<in>`` and accept leading batch axes where their docstring says so.

Not here, and why: the compiled kernels (`handbridge.hand.pose.is_rigid`, the per-finger
chains of `handbridge.retarget.finger_search`) unroll their rotations into scalar code
numba compiles; ``vision/model_fit/geometry.py`` keeps its own rotation-vector helpers
(``_rotvecs``, with OpenCV near pi, ``_rodrigues`` and the compiled ``_rotation``: they
round differently from these, so folding them in is to be checked against the eval
table); ``retarget/robot.py`` composes MJCF body quaternions with MuJoCo's own ``mju_*``
functions on the spec it edits.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandbridgeError

ROTATION_TOL = 1e-6
"""Largest ``|R^T R - I|`` entry and ``|det R - 1|`` `check_transform` accepts."""


def skew(v: ArrayLike) -> np.ndarray:
    """(..., 3, 3) cross-product matrices ``[v]x`` of (..., 3) vectors: ``[v]x w = v × w``."""
    a = np.asarray(v, dtype=np.float64)
    k = np.zeros((*a.shape[:-1], 3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return k


def matrix_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> np.ndarray:
    """(..., 3, 3) rotations by ``angle`` [rad] (any shape) about one ``axis`` (3,).

    The axis is normalised first; ``angle`` may be a scalar or an array of angles.
    """
    k = np.asarray(axis, dtype=np.float64)
    kx = skew(k / np.linalg.norm(k))
    a = np.asarray(angle, dtype=np.float64)[..., None, None]
    return np.asarray(np.eye(3) + np.sin(a) * kx + (1.0 - np.cos(a)) * (kx @ kx))


def matrix_from_rotvec(rotvec: ArrayLike) -> np.ndarray:
    """(..., 3, 3) rotation matrices of (..., 3) rotation vectors [rad] (Rodrigues)."""
    v = np.asarray(rotvec, dtype=np.float64)
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    k = skew(v)
    safe = np.where(theta > 1e-12, theta, 1.0)
    a = np.where(theta > 1e-12, np.sin(theta) / safe, 1.0)
    b = np.where(theta > 1e-12, (1.0 - np.cos(theta)) / safe**2, 0.5)
    return np.asarray(np.eye(3) + a * k + b * (k @ k))


def rotvec_from_matrix(R: ArrayLike) -> np.ndarray:
    """(..., 3) rotation vectors [rad] of (..., 3, 3) rotations (angles below pi)."""
    m = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(m, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    v = np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )
    sin = np.sin(theta)
    scale = np.where(sin > 1e-9, theta / (2 * np.where(sin > 1e-9, sin, 1.0)), 0.5)
    return np.asarray(v * scale[..., None])


def matrix_from_euler_xyz_deg(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    """(3, 3) rotation ``Rz @ Ry @ Rx`` from angles about the fixed x, y, z axes [deg]."""
    ax, ay, az = (math.radians(a) for a in (rx_deg, ry_deg, rz_deg))
    cx, sx, cy, sy, cz, sz = (f(a) for a in (ax, ay, az) for f in (math.cos, math.sin))
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(Rz @ Ry @ Rx)


def quat_from_matrix(R: ArrayLike) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a (3, 3) rotation matrix."""
    m = np.asarray(R, dtype=np.float64)
    q = np.empty(4)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[:] = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    if q[0] < 0.0:
        q = -q
    return np.asarray(q / np.linalg.norm(q))


def matrix_from_quat(q: ArrayLike) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_angle_deg(R: ArrayLike) -> float:
    """Rotation angle of a (3, 3) rotation matrix [deg] (0 for the identity)."""
    c = (float(np.trace(np.asarray(R, dtype=np.float64))) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def transform_from(R: ArrayLike, p: ArrayLike) -> np.ndarray:
    """(..., 4, 4) rigid transforms of (..., 3, 3) rotations and (..., 3) translations [m].

    The batch axes of ``R`` and ``p`` broadcast against each other.
    """
    rot = np.asarray(R, dtype=np.float64)
    pos = np.asarray(p, dtype=np.float64)
    batch = np.broadcast_shapes(rot.shape[:-2], pos.shape[:-1])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = rot
    T[..., :3, 3] = pos
    T[..., 3, 3] = 1.0
    return T


def invert_transform(a_to_b: ArrayLike) -> np.ndarray:
    """``b_to_a`` of a rigid (..., 4, 4) ``a_to_b``: (R^T, -R^T p), exact for rigid input."""
    T = np.asarray(a_to_b, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return transform_from(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def check_transform(
    a_to_b: ArrayLike, what: str, error: type[HandbridgeError] = HandbridgeError
) -> np.ndarray:
    """``a_to_b`` as a float64 (4, 4) rigid transform, or ``error`` saying what is wrong.

    Checks the shape, finiteness, a proper rotation block (orthonormal, det +1 within
    `ROTATION_TOL`) and the last row (0, 0, 0, 1).
    """
    T = np.asarray(a_to_b, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise error(f"{what} must be a finite (4, 4) rigid transform; got shape {T.shape}")
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > ROTATION_TOL or abs(np.linalg.det(R) - 1.0) > (
        ROTATION_TOL
    ):
        raise error(f"{what} has a rotation block that is not a proper rotation")
    if np.max(np.abs(T[3] - (0.0, 0.0, 0.0, 1.0))) > 1e-12:
        raise error(f"{what} last row must be (0, 0, 0, 1); got {T[3].tolist()}")
    return T


__all__ = [
    "ROTATION_TOL",
    "check_transform",
    "invert_transform",
    "matrix_from_axis_angle",
    "matrix_from_euler_xyz_deg",
    "matrix_from_quat",
    "matrix_from_rotvec",
    "quat_from_matrix",
    "rotation_angle_deg",
    "rotvec_from_matrix",
    "skew",
    "transform_from",
]
