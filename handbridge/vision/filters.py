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


@dataclass(frozen=True)
class FilterConfig:
    """Noise levels of the 3D constant-velocity filters.

    Attributes:
        accel_std: white acceleration noise [m/s^2] (how fast the motion may change).
        meas_std: measurement noise [m].
        gate: measurements further than this many standard deviations from the
            prediction are rejected (outliers).
        max_gap: a point not measured for longer than this [s] is reset on its next
            measurement, and meanwhile held still (its velocity is dropped: a constant
            velocity extrapolated over a long gap runs far away from the hand).
    """

    accel_std: float = 8.0
    meas_std: float = 0.003
    gate: float = 6.0
    max_gap: float = 0.5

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
        """Advance to time ``t`` [s]; returns the (P, 3) predicted positions."""
        if self.time is None:
            self.time = t
            return self.x.copy()
        dt = max(t - self.time, 0.0)
        self.time = t
        if dt > 0:
            q = self.config.accel_std**2
            f = np.array([[1.0, dt], [0.0, 1.0]])
            qm = q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
            stale = (t - self.last) > self.config.max_gap
            if stale.any():
                self.v[stale] = 0.0  # unmeasured for long: hold the position
            self.x = self.x + self.v * dt
            self.P = f @ self.P @ f.T + qm
        return self.x.copy()

    def update(self, z: ArrayLike, mask: ArrayLike) -> np.ndarray:
        """Fuse measurements ``z`` (P, 3) [m] where ``mask`` (P,) is True.

        Points whose measurement falls outside the gate are not updated. Returns the
        (P,) bool of accepted measurements.
        """
        cfg = self.config
        zz = np.asarray(z, dtype=np.float64)
        m = np.asarray(mask, dtype=bool) & np.isfinite(zz).all(axis=1)
        t = self.time if self.time is not None else 0.0
        fresh = m & (~self.initialised | (t - self.last > cfg.max_gap))
        r = cfg.meas_std**2
        if fresh.any():
            self.x[fresh] = zz[fresh]
            self.v[fresh] = 0.0
            self.P[fresh] = np.array([[r, 0.0], [0.0, 1.0]])
        upd = m & ~fresh
        accepted = fresh.copy()
        if upd.any():
            s = self.P[upd, 0, 0] + r  # innovation variance per axis
            innov = zz[upd] - self.x[upd]
            d2 = (innov**2).sum(axis=1) / s
            ok = d2 <= (cfg.gate**2) * 3
            idx = np.flatnonzero(upd)[ok]
            if len(idx):
                s_ok = s[ok]
                k = self.P[idx, :, 0] / s_ok[:, None]  # (n, 2) gain
                inn = innov[ok]
                self.x[idx] += k[:, 0:1] * inn
                self.v[idx] += k[:, 1:2] * inn
                p = self.P[idx]
                self.P[idx] = p - k[:, :, None] * p[:, 0:1, :]
                accepted[idx] = True
        self.last[accepted] = t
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
