"""3D constant-velocity point filters (handbridge.vision.filters)."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.vision.filters import FilterConfig, PointFilter, frame_from_points, frame_points


def test_filter_follows_constant_velocity(rng: np.random.Generator) -> None:
    f = PointFilter(2, FilterConfig(accel_std=0.5, meas_std=0.001))
    v = np.array([[0.2, -0.1, 0.05], [0.0, 0.3, 0.0]])  # [m/s]
    x0 = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.6]])
    for i in range(30):
        t = i / 15.0
        f.predict(t)
        z = x0 + v * t + rng.normal(0.0, 0.001, (2, 3))
        assert f.update(z, np.ones(2, bool)).all()
    pred = f.predict(30 / 15.0)
    np.testing.assert_allclose(pred, x0 + v * 2.0, atol=0.004)


def test_filter_rejects_outlier_and_keeps_unmeasured() -> None:
    f = PointFilter(2)
    for i in range(5):
        f.predict(i / 15.0)
        f.update(np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5]]), np.ones(2, bool))
    f.predict(5 / 15.0)
    acc = f.update(np.array([[0.3, 0.0, 0.5], [np.nan, np.nan, np.nan]]), np.ones(2, bool))
    assert not acc.any()  # 30 cm jump gated out; NaN never fused
    np.testing.assert_allclose(f.x, [[0.0, 0.0, 0.5], [0.1, 0.0, 0.5]], atol=1e-6)


def test_unmeasured_point_is_held_after_max_gap() -> None:
    """A moving point that stops being measured is extrapolated only up to max_gap,
    then held (a long constant-velocity extrapolation would leave the hand)."""
    cfg = FilterConfig(max_gap=0.5)
    f = PointFilter(1, cfg)
    for i in range(15):
        t = i / 15.0
        f.predict(t)
        f.update(np.array([[0.5 * t, 0.0, 0.5]]), np.ones(1, bool))
    last = 14 / 15.0
    at_gap = None
    for i in range(15, 90):  # 5 s without measurements
        t = i / 15.0
        p = f.predict(t)
        if at_gap is None and t - last > cfg.max_gap:
            at_gap = p.copy()
    assert at_gap is not None
    np.testing.assert_allclose(f.x, at_gap, atol=1e-9)
    assert abs(float(f.x[0, 0]) - 0.5 * last) < 0.5 * (cfg.max_gap + 0.1)


def test_frame_points_round_trip() -> None:
    c, s = np.cos(0.3), np.sin(0.3)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [0.1, -0.2, 0.5]
    np.testing.assert_allclose(frame_from_points(frame_points(pose, 0.09)), pose, atol=1e-12)


def test_filter_config_validated() -> None:
    with pytest.raises(ConfigError, match="max_gap"):
        FilterConfig(max_gap=0.0)


class _RefFilter:
    """The former numpy constant-velocity filter (reference of the compiled kernels)."""

    def __init__(self, count: int, cfg: FilterConfig) -> None:
        self.cfg = cfg
        self.x = np.full((count, 3), np.nan)
        self.v = np.zeros((count, 3))
        self.P = np.tile(np.eye(2), (count, 1, 1))
        self.last = np.full(count, -np.inf)
        self.time: float | None = None

    def predict(self, t: float) -> np.ndarray:
        if self.time is None:
            self.time = t
            return self.x.copy()
        dt = max(t - self.time, 0.0)
        self.time = t
        if dt > 0:
            f = np.array([[1.0, dt], [0.0, 1.0]])
            qm = self.cfg.accel_std**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
            self.v[(t - self.last) > self.cfg.max_gap] = 0.0
            self.x = self.x + self.v * dt
            self.P = f @ self.P @ f.T + qm
        return self.x.copy()

    def update(self, z: np.ndarray, mask: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        m = mask & np.isfinite(z).all(axis=1)
        t = self.time if self.time is not None else 0.0
        init = np.isfinite(self.x).all(axis=1)
        fresh = m & (~init | (t - self.last > cfg.max_gap))
        r = cfg.meas_std**2
        self.x[fresh], self.v[fresh] = z[fresh], 0.0
        self.P[fresh] = np.array([[r, 0.0], [0.0, 1.0]])
        upd = np.flatnonzero(m & ~fresh)
        accepted = fresh.copy()
        s = self.P[upd, 0, 0] + r
        innov = z[upd] - self.x[upd]
        ok = (innov**2).sum(axis=1) / s <= cfg.gate**2 * 3
        idx = upd[ok]
        k = self.P[idx, :, 0] / s[ok][:, None]
        self.x[idx] += k[:, 0:1] * innov[ok]
        self.v[idx] += k[:, 1:2] * innov[ok]
        self.P[idx] = self.P[idx] - k[:, :, None] * self.P[idx][:, 0:1, :]
        accepted[idx] = True
        self.last[accepted] = t
        return accepted


def test_compiled_filter_equals_the_numpy_reference(rng: np.random.Generator) -> None:
    cfg = FilterConfig(max_gap=0.2)
    got, ref = PointFilter(5, cfg), _RefFilter(5, cfg)
    truth = rng.normal(0, 0.05, (5, 3)) + np.array([0.0, 0.0, 0.5])
    t = 0.0
    for step in range(60):
        t += 1 / 15 if step % 11 else 0.4  # now and then a gap longer than max_gap
        truth += rng.normal(0, 0.004, (5, 3))
        z = truth + rng.normal(0, 0.002, (5, 3))
        z[rng.random(5) < 0.1] += 0.2  # outliers, rejected by the gate
        z[rng.random(5) < 0.1] = np.nan
        mask = rng.random(5) < 0.8
        np.testing.assert_allclose(got.predict(t), ref.predict(t), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got.update(z, mask), ref.update(z, mask))
        np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.v, ref.v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.P, ref.P, rtol=1e-9, atol=1e-15)
        np.testing.assert_array_equal(got.last, ref.last)
