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
