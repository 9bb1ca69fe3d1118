"""A lost hand's second cold-step miss from ``near_px`` on the same pixels counts as a
far miss: its search waits while its blobs stay put (`ColdPause`'s ``near_px``,
``still``, ``still_area``)."""

from __future__ import annotations

import numpy as np
import pytest
from test_bimanual import RIG
from test_bimanual_cold_pause import _cold_steps

from handbridge.errors import ConfigError
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.cold_pause import ColdPause, ColdPauseConfig

HERE = np.array([0.0, 0.0, 0.5])
AREA = 5000.0


def _pause() -> ColdPause:
    cfg = ColdPauseConfig(miss_px=3.0, near_px=2.0, still=0.003, still_area=0.03, moved=0.02)
    return ColdPause(cfg)


def test_a_second_2_px_miss_on_the_same_blobs_waits_as_a_far_miss() -> None:
    pause = _pause()
    pause.ran(0, 2.5, HERE, AREA)
    assert not pause.paused(0)  # a first one does not wait
    pause.ran(0, 2.2, HERE + np.array([0.002, 0.0, 0.0]), AREA * 1.02)
    assert pause.paused(0)
    # it waits as after a far miss: until the blobs move ``moved``
    assert pause.waits(0, True, HERE + np.array([0.01, 0.0, 0.0]))
    assert not pause.waits(0, True, HERE + np.array([0.025, 0.0, 0.0]))
    assert pause.skipped == [1, 0]


@pytest.mark.parametrize(
    ("rms", "shift", "grow", "area"),
    [
        (1.5, 0.0, 1.0, AREA),  # nearer: it may seed the next fit or pass as partial
        (2.5, 0.004, 1.0, AREA),  # the blobs moved
        (2.5, 0.0, 1.04, AREA),  # the blobs grew
        (2.5, 0.0, 1.0, None),  # the area unknown
    ],
)
def test_a_second_miss_waits_only_when_near_px_on_the_same_blobs(
    rms: float, shift: float, grow: float, area: float | None
) -> None:
    pause = _pause()
    pause.ran(0, 2.5, HERE, AREA)
    pause.ran(0, rms, HERE + np.array([shift, 0.0, 0.0]), None if area is None else area * grow)
    assert not pause.paused(0)


def test_a_fit_between_the_misses_or_near_px_inf_never_waits() -> None:
    pause = _pause()
    pause.ran(1, 2.5, HERE, AREA)
    pause.ran(1, 0.3, HERE, AREA)  # an accepted fit: the next miss is a first one
    pause.ran(1, 2.5, HERE, AREA)
    assert not pause.paused(1)
    off = ColdPause(ColdPauseConfig(near_px=float("inf")))
    off.ran(1, 2.5, HERE, AREA)
    off.ran(1, 2.5, HERE, AREA)
    assert not off.paused(1)


@pytest.mark.parametrize("field", ["near_px", "still", "still_area"])
def test_bad_still_settings_are_named(field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        ColdPauseConfig(**{field: -1.0})


def test_a_still_blob_no_model_fits_is_not_searched_every_frame() -> None:
    """A skin ellipse that stays put, whose cold steps miss by 1.1-1.3 px, then by 4 and
    5 px (frames 4-5): with the far-miss rule out of reach (``miss_px`` 9) the second
    miss from ``near_px`` (2) on the same pixels makes the slot's search wait; with
    ``near_px`` inf (never) it searches on (8 steps, then ``cold_wait``)."""
    still = [None, (-0.15, 0.01, 0.52)]
    paused = BimanualTracker(RIG, BimanualConfig(cold_pause=ColdPauseConfig(miss_px=9.0)))
    steps = _cold_steps(paused, still, 12)
    assert sum(f.count("slot1") for f in steps) <= 5, steps
    assert all("slot1" not in f for f in steps[-6:]), steps
    assert paused.cold_pause is not None and paused.cold_pause.skipped[1] >= 6
    never = BimanualConfig(cold_pause=ColdPauseConfig(miss_px=9.0, near_px=float("inf")))
    always = _cold_steps(BimanualTracker(RIG, never), still, 12)
    assert sum(f.count("slot1") for f in always) >= 8, always
