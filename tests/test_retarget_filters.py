"""Jitter filters: low-pass and One Euro."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError, RetargetConfigError
from handbridge.retarget import FilterSettings, LowPassFilter, OneEuroFilter, make_filter
from handbridge.retarget.filters import IdentityFilter


def test_lowpass_converges_and_resets() -> None:
    f = LowPassFilter(0.5)
    assert f(np.array([1.0]), 0.0)[0] == 1.0
    assert f(np.array([3.0]), 0.1)[0] == 2.0
    assert f(np.array([3.0]), 0.2)[0] == 2.5
    f.reset()
    assert f(np.array([7.0]), 0.3)[0] == 7.0
    with pytest.raises(ConfigError, match="alpha"):
        LowPassFilter(0.0)


def test_one_euro_cuts_jitter_and_follows_motion(rng: np.random.Generator) -> None:
    t = np.arange(300) / 30.0
    still = 0.05 + 0.002 * rng.normal(size=(300, 5, 3))  # 2 mm jitter at rest
    f = OneEuroFilter(min_cutoff=1.0, beta=20.0)
    out = np.array([f(x, ti) for x, ti in zip(still, t, strict=True)])
    assert out[30:].std() < 0.4 * still[30:].std()
    f.reset()
    ramp = 0.3 * t[:, None]  # 0.3 m/s: the speed term opens the filter
    out = np.array([f(x, ti) for x, ti in zip(ramp, t, strict=True)])
    lag_fast = np.abs(out[100:] - ramp[100:]).max()
    slow = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    out_slow = np.array([slow(x, ti) for x, ti in zip(ramp, t, strict=True)])
    assert lag_fast < 0.5 * np.abs(out_slow[100:] - ramp[100:]).max()


def test_one_euro_repeated_timestamp_keeps_state() -> None:
    f = OneEuroFilter()
    f(np.zeros(3), 1.0)
    np.testing.assert_array_equal(f(np.ones(3), 1.0), np.zeros(3))


def test_make_filter_kinds() -> None:
    assert isinstance(make_filter(FilterSettings()), IdentityFilter)
    assert isinstance(make_filter(FilterSettings(kind="lowpass", alpha=0.3)), LowPassFilter)
    assert isinstance(make_filter(FilterSettings(kind="one_euro")), OneEuroFilter)
    with pytest.raises(RetargetConfigError, match="alpha"):
        FilterSettings(kind="lowpass", alpha=1.5)
