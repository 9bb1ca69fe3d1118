"""The boundary checks of `handbridge.errors` and the configs that use them."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from handbridge.batch import BatchConfig
from handbridge.errors import ConfigError, check_at_least
from handbridge.io.capture import CaptureConfig
from handbridge.io.video_encoder import VideoConfig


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
