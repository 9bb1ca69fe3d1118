"""A lost hand's cold search waits after a far miss while its blobs stay put
(`ColdPause`, ``BimanualConfig.cold_pause``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from test_bimanual import RIG, _frame

from handbridge.errors import ConfigError
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.cold_pause import ColdPause, ColdPauseConfig

HERE = np.array([0.0, 0.0, 0.5])
# the ellipses' cold steps miss by 1-4 px: far from 3 px on
AT_3PX = BimanualConfig(cold_pause=ColdPauseConfig(miss_px=3.0))


def test_a_far_miss_waits_until_the_blobs_move_or_long_enough() -> None:
    pause = ColdPause(ColdPauseConfig(miss_px=3.0, moved=0.02, frames=3))
    pause.ran(0, 4.0, HERE)
    assert pause.waits(0, True, HERE + np.array([0.01, 0.0, 0.0]))
    assert not pause.waits(0, False, HERE)  # no step due: nothing waits (not counted)
    assert not pause.waits(1, True, HERE)  # the other slot was not paused
    assert not pause.waits(0, True, HERE + np.array([0.0, 0.0, 0.025]))  # its blobs moved
    assert not pause.paused(0)
    pause.ran(0, 9.0, HERE)
    assert [pause.waits(0, True, HERE) for _ in range(4)] == [True, True, True, False]
    assert pause.skipped == [4, 0]


def test_a_near_miss_or_no_fit_never_waits() -> None:
    pause = ColdPause(ColdPauseConfig(miss_px=3.0))
    pause.ran(0, 2.9, HERE)
    assert not pause.waits(0, True, HERE)
    pause.ran(0, 5.0, HERE)
    pause.ran(0, None, HERE)  # a step that fitted nothing ends the pause
    assert not pause.waits(0, True, HERE)


@pytest.mark.parametrize("field", ["miss_px", "moved", "frames"])
def test_bad_settings_are_named(field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        ColdPauseConfig(**{field: -1})


def _cold_steps(tracker: BimanualTracker, hands: list[Any], frames: int) -> list[list[str]]:
    """Per frame, which of the tracker's hand trackers (slot 0, slot 1, a spare) ran a
    cold search step, over ``frames`` frames of the skin ellipses ``hands``."""
    steps: list[str] = []
    names = {id(tr): f"slot{s}" for s, tr in enumerate(tracker.trackers)}
    names.update({id(tr): "spare" for tr in tracker.sides.spares})
    for tr in (*tracker.trackers, *tracker.sides.spares):
        fit = tr._fit
        assert fit is not None
        step = fit.cold_step

        def recorded(*a: Any, _step: Any = step, _name: str = names[id(tr)], **kw: Any) -> Any:
            steps.append(_name)
            return _step(*a, **kw)

        fit.cold_step = recorded  # type: ignore[method-assign]
    out = []
    for k in range(frames):
        steps.clear()
        tracker.observe(_frame(k, hands))
        out.append(list(steps))
    return out


def test_a_hand_no_model_fits_stops_searching_while_its_blob_stays() -> None:
    """A skin ellipse that stays put: no hand model fits it (its cold steps miss by
    1-4 px), so after its first far miss (>= 3 px here, on frame 4) the slot's search waits;
    with the pause off it searches on (8 steps, then ``cold_wait``)."""
    still = [None, (-0.15, 0.01, 0.52)]
    paused = BimanualTracker(RIG, AT_3PX)
    steps = _cold_steps(paused, still, 12)
    assert paused.cold_pause is not None
    assert sum(f.count("slot1") for f in steps) <= 5, steps
    assert all("slot1" not in f for f in steps[-6:]), steps
    assert paused.cold_pause.skipped[1] >= 6
    always = _cold_steps(BimanualTracker(RIG, BimanualConfig(cold_pause=None)), still, 12)
    assert sum(f.count("slot1") for f in always) >= 8, always


def test_the_search_resumes_when_the_blob_moves() -> None:
    """The same ellipse moving 3 cm a frame: a far miss pauses its search (frame 5),
    which resumes on the next frame, the blob having moved."""
    tracker = BimanualTracker(RIG, AT_3PX)
    pause = tracker.cold_pause
    assert pause is not None
    runs, paused = 0, []
    for k in range(8):
        hands = [None, (-0.15 + 0.03 * k, 0.01, 0.52)]
        runs += sum(f.count("slot1") for f in _cold_steps_once(tracker, hands, k))
        paused.append(pause.paused(1))
    assert any(paused) and pause.skipped == [0, 0] and runs >= 6, paused


def _cold_steps_once(tracker: BimanualTracker, hands: list[Any], k: int) -> list[list[str]]:
    """`_cold_steps` of the single frame ``k`` (the recorders installed once)."""
    if not hasattr(tracker, "_recorded"):
        tracker._recorded = []  # type: ignore[attr-defined]
        for s, tr in enumerate(tracker.trackers):
            fit = tr._fit
            assert fit is not None
            step = fit.cold_step

            def recorded(*a: Any, _step: Any = step, _s: int = s, **kw: Any) -> Any:
                tracker._recorded.append(f"slot{_s}")  # type: ignore[attr-defined]
                return _step(*a, **kw)

            fit.cold_step = recorded  # type: ignore[method-assign]
    tracker._recorded.clear()  # type: ignore[attr-defined]
    tracker.observe(_frame(k, hands))
    return [list(tracker._recorded)]  # type: ignore[attr-defined]


def test_a_side_test_spare_waits_after_its_own_far_miss() -> None:
    """A still skin ellipse, far from 1 px on: the new track's spare (the other side's
    model) runs a cold step on the first frame and misses by far; with its pause it
    waits on the next frame its step is due (frame 2), without it searches again. The
    test ends the same ("own": neither model fits), on the same frame."""
    still = [None, (-0.15, 0.01, 0.52)]
    near = ColdPauseConfig(miss_px=1.0)
    runs = {}
    for on in (True, False):
        tracker = BimanualTracker(RIG, BimanualConfig(cold_pause=near, spare_pause=on))
        steps = _cold_steps(tracker, still, 6)
        runs[on] = [f.count("spare") for f in steps]
        assert tracker.slots[1].tracked and not any(tracker.sides.running)
        assert tracker.conflict is False
    assert runs[True] == [1, 0, 0, 0, 0, 0], runs
    assert runs[False][0] == 1 and sum(runs[False]) >= 2, runs
    paused = BimanualTracker(RIG, BimanualConfig(cold_pause=near))
    _cold_steps(paused, still, 6)
    assert paused.sides.pause is not None and paused.sides.pause.skipped == [0, 1]
    assert BimanualTracker(RIG, BimanualConfig(spare_pause=False)).sides.pause is None
