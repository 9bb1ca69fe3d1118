"""The boundary checks of `handbridge.errors` and the configs that use them."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import pytest

from handbridge.batch import BatchConfig
from handbridge.errors import ConfigError, check_at_least, check_positive
from handbridge.io.capture import CaptureConfig
from handbridge.io.video_encoder import VideoConfig
from handbridge.retarget.teleop_safety import SafetyConfig, WristSafetyConfig
from handbridge.vision.detector.fusion import FusionConfig
from handbridge.vision.hand_shape import HandShapeConfig


def test_check_at_least_names_the_value_and_the_bound() -> None:
    check_at_least(1, 1, "workers")  # the bound itself is allowed
    with pytest.raises(ConfigError, match=r"^workers must be >= 1, got 0$"):
        check_at_least(0, 1, "workers")
    with pytest.raises(ConfigError, match=r"^memory_mb must be >= 64 MiB, got 32$"):
        check_at_least(32, 64, "memory_mb", "MiB")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: BatchConfig(workers=0), "workers must be >= 1, got 0"),
        (lambda: BatchConfig(memory_mb=63), "memory_mb must be >= 64 MiB, got 63"),
        (lambda: CaptureConfig(chunk_size=1000), "chunk_size must be >= 1024 bytes, got 1000"),
        (lambda: VideoConfig(gop=0), "gop must be >= 1 frame, got 0"),
        (lambda: VideoConfig(threads=0), "threads must be >= 1, got 0"),
    ],
)
def test_configs_refuse_values_below_their_bound(make: Callable[[], object], message: str) -> None:
    with pytest.raises(ConfigError, match=f"^{message}$"):
        make()


def test_check_positive_refuses_zero_negative_and_non_finite() -> None:
    check_positive(SimpleNamespace(a=1e-9, b=3.0), ("a", "b"))
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ConfigError, match=rf"^limit b must be > 0, got {bad!r}$"):
            check_positive(SimpleNamespace(a=1.0, b=bad), ("a", "b"), "limit ")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: SafetyConfig(ease_time=0.0), "safety ease_time must be > 0, got 0.0"),
        (lambda: SafetyConfig(max_dt=float("inf")), "safety max_dt must be > 0, got inf"),
        (lambda: WristSafetyConfig(max_speed=-1.0), "wrist safety max_speed must be > 0, got -1.0"),
        (
            lambda: WristSafetyConfig(max_angular_acceleration=float("nan")),
            "wrist safety max_angular_acceleration must be > 0, got nan",
        ),
    ],
)
def test_safety_configs_refuse_limits_that_are_not_positive(
    make: Callable[[], object], message: str
) -> None:
    with pytest.raises(ConfigError, match=f"^{message}$"):
        make()


def test_check_at_least_refuses_nan() -> None:
    # NaN compares false with every bound: a plain `value < low` test would let it pass
    with pytest.raises(ConfigError, match=r"rms must be >= 0\.0 px, got nan"):
        check_at_least(float("nan"), 0.0, "rms", "px")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: FusionConfig(miss_wait=0), "FusionConfig.miss_wait must be >= 1 frames"),
        (lambda: FusionConfig(fill_gate=0.0), "FusionConfig.fill_gate must be > 0"),
        (lambda: FusionConfig(weak_rms_px=float("nan")), "weak_rms_px must be >= 0 px"),
        (lambda: HandShapeConfig(resolution=0.0), "shape resolution must be > 0"),
        (lambda: HandShapeConfig(hysteresis=float("nan")), "shape hysteresis must be >= 0.0"),
        (lambda: HandShapeConfig(refits=0), "shape refits must be >= 1"),
    ],
)
def test_perception_configs_refuse_bad_limits(make: Callable[[], object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make()
