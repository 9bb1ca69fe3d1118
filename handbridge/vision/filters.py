"""Kalman filters in 3D: constant-velocity models for fingertips and the palm frame.

The thesis (5.2) notes that a linear predictor in the image fails for non-linear motion
and suggests a Kalman filter on 3D points, where the motion is closer to linear. Here
every 3D point has a constant-velocity state (position [m], velocity [m/s]) with white
acceleration noise; the axes are independent and share one covariance, so P points are
filtered at once with (P, 2, 2) covariances. The palm frame is filtered as three points
(origin, origin + L z, origin + L y) and rebuilt orthonormal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError
from handbridge.jit import njit


@dataclass(frozen=True)
class FilterConfig:
    """Noise levels of the 3D constant-velocity filters."""

    accel_std: float = 8.0
    """White acceleration noise [m/s^2] (how fast the motion may change)."""
    meas_std: float = 0.003
    """Measurement noise [m]."""
    gate: float = 6.0
    """Measurements further than this many standard deviations from the prediction are rejected
    (outliers)."""
    max_gap: float = 0.5
    """A point not measured for longer than this [s] is reset on its next measurement, and
    meanwhile held still (its velocity is dropped: a constant velocity extrapolated over a long
    gap runs far away from the hand)."""

    def __post_init__(self) -> None:
        for name in ("accel_std", "meas_std", "gate", "max_gap"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"filter {name} must be > 0, got {getattr(self, name)}")


class PointFilter:
    """Constant-velocity Kalman filter of P 3D points, vectorised over points.

    State per point: position x (3,) [m], velocity v (3,) [m/s]; covariance (2, 2) per
    point (the same for the three axes).
    """

    def __init__(self, count: int, config: FilterConfig | None = None) -> None:
        self.config = config or FilterConfig()
        self.count = count
        self.x = np.full((count, 3), np.nan)
        self.v = np.zeros((count, 3))
        self.P = np.tile(np.eye(2), (count, 1, 1))
        self.last = np.full(count, -np.inf)  # time of the last measurement [s]
        self.time: float | None = None

    @property
    def initialised(self) -> np.ndarray:
        """(P,) bool: the point has a state."""
        return np.isfinite(self.x).all(axis=1)

    def reset(self) -> None:
        """Forget every point."""
        self.x[:] = np.nan
        self.v[:] = 0.0
        self.P[:] = np.eye(2)
        self.last[:] = -np.inf
        self.time = None

    def predict(self, t: float) -> np.ndarray:
        """Advance to time ``t`` [s]; returns the (P, 3) predicted positions.

        Points unmeasured for longer than ``max_gap`` are held (velocity dropped).
        """
        if self.time is None:
            self.time = t
            return self.x.copy()
        dt = max(t - self.time, 0.0)
        self.time = t
        if dt > 0:
            cfg = self.config
            _predict_kernel(self.x, self.v, self.P, self.last, t, dt, cfg.accel_std, cfg.max_gap)
        return self.x.copy()

    def update(self, z: ArrayLike, mask: ArrayLike) -> np.ndarray:
        """Fuse measurements ``z`` (P, 3) [m] where ``mask`` (P,) is True.

        Points whose measurement falls outside the gate are not updated. Returns the
        (P,) bool of accepted measurements.
        """
        cfg = self.config
        zz = np.ascontiguousarray(z, dtype=np.float64).reshape(self.count, 3)
        m = np.ascontiguousarray(mask, dtype=np.bool_).reshape(self.count)
        t = self.time if self.time is not None else 0.0
        return _update_kernel(
            self.x, self.v, self.P, self.last, zz, m, t, cfg.meas_std**2, cfg.gate, cfg.max_gap
        )


@njit
def _predict_kernel(
    x: np.ndarray,
    v: np.ndarray,
    P: np.ndarray,
    last: np.ndarray,
    t: float,
    dt: float,
    accel_std: float,
    max_gap: float,
) -> None:
    """Constant-velocity prediction by ``dt`` [s] > 0, in place: x += v dt,
    P = F P F^T + Q (white acceleration ``accel_std`` [m/s^2]); points unmeasured for
    more than ``max_gap`` [s] at time ``t`` lose their velocity first."""
    q = accel_std**2
    q00, q01, q11 = q * dt**4 / 4, q * dt**3 / 2, q * dt**2
    for i in range(len(x)):
        if (t - last[i]) > max_gap:
            v[i, 0] = v[i, 1] = v[i, 2] = 0.0
        for a in range(3):
            x[i, a] = x[i, a] + v[i, a] * dt
        p00, p01, p10, p11 = P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1]
        # F P F^T with F = [[1, dt], [0, 1]]
        a00 = p00 + dt * p10
        a01 = p01 + dt * p11
        P[i, 0, 0] = a00 + a01 * dt + q00
        P[i, 0, 1] = a01 + q01
        P[i, 1, 0] = p10 + dt * p11 + q01
        P[i, 1, 1] = p11 + q11


@njit
def _update_kernel(
    x: np.ndarray,
    v: np.ndarray,
    P: np.ndarray,
    last: np.ndarray,
    z: np.ndarray,
    mask: np.ndarray,
    t: float,
    r: float,
    gate: float,
    max_gap: float,
) -> np.ndarray:
    """Kalman update in place with measurements ``z`` (P, 3) [m] where ``mask``; returns
    the (P,) accepted ones. A point without a state, or unmeasured for more than
    ``max_gap`` [s], restarts at its measurement (variance ``r`` [m^2]); the others are
    updated when their innovation is within ``gate`` standard deviations (per axis, the
    squared distance against 3 gate^2)."""
    n = len(x)
    accepted = np.zeros(n, np.bool_)
    for i in range(n):
        if not mask[i] or not (
            np.isfinite(z[i, 0]) and np.isfinite(z[i, 1]) and np.isfinite(z[i, 2])
        ):
            continue
        init = np.isfinite(x[i, 0]) and np.isfinite(x[i, 1]) and np.isfinite(x[i, 2])
        if not init or t - last[i] > max_gap:
            for a in range(3):
                x[i, a] = z[i, a]
                v[i, a] = 0.0
            P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = r, 0.0, 0.0, 1.0
            accepted[i] = True
            continue
        s = P[i, 0, 0] + r  # innovation variance per axis
        d2 = 0.0
        for a in range(3):
            d2 += (z[i, a] - x[i, a]) ** 2
        if not d2 / s <= (gate**2) * 3:
            continue
        k0 = P[i, 0, 0] / s
        k1 = P[i, 1, 0] / s
        for a in range(3):
            inn = z[i, a] - x[i, a]
            x[i, a] += k0 * inn
            v[i, a] += k1 * inn
        p00, p01 = P[i, 0, 0], P[i, 0, 1]
        P[i, 0, 0] = p00 - k0 * p00
        P[i, 0, 1] = p01 - k0 * p01
        P[i, 1, 0] = P[i, 1, 0] - k1 * p00
        P[i, 1, 1] = P[i, 1, 1] - k1 * p01
        accepted[i] = True
    for i in range(n):
        if accepted[i]:
            last[i] = t
    return accepted


def frame_points(pose: np.ndarray, length: float) -> np.ndarray:
    """(3, 3) points representing a frame: origin, origin + L z, origin + L y."""
    o = pose[:3, 3]
    return np.stack([o, o + length * pose[:3, 2], o + length * pose[:3, 1]])


def frame_from_points(points: np.ndarray) -> np.ndarray:
    """(4, 4) frame from `frame_points` output (Gram-Schmidt on z then y)."""
    o, pz, py = points
    z = pz - o
    z = z / max(float(np.linalg.norm(z)), 1e-12)
    y = py - o
    y = y - z * float(y @ z)
    y = y / max(float(np.linalg.norm(y)), 1e-12)
    x = np.array([y[1] * z[2] - y[2] * z[1], y[2] * z[0] - y[0] * z[2], y[0] * z[1] - y[1] * z[0]])
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, o
    return pose
