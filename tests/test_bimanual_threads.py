"""The two hands measured at once (`BimanualTracker(threads=True)`): the second hand in a
thread of its own on every frame both hands are measured, skin adaptation frames
included (the shared skin model adapts after both hands measured, in slot order), with
the same outputs as one after the other; the two hands' regions found at the same time
(each with its own tip radius, no lock); the two-hand loop's config switches it."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest
from test_bimanual import RIG, _frame

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.pipeline_bimanual import BimanualLoopConfig
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualTracker
from handbridge.vision.tracker import HandTracker


def _crossing(k: int) -> list[tuple[float, float, float] | None]:
    """Two skin ellipses that near each other and cross (one behind the other)."""
    return [(0.15 - 0.012 * k, 0.0, 0.50), (-0.15 + 0.012 * k, 0.01, 0.56)]


def _outputs(obs: Any) -> list[tuple[Any, ...]]:
    return [
        (
            h.has_hand,
            h.track_id,
            h.flags,
            np.asarray(h.palm_pose).tobytes(),
            h.tips.tobytes(),
            h.tips_seen.tobytes(),
        )
        for h in obs.hands
    ]


def _where_measured(tracker: BimanualTracker, slot: int) -> list[str]:
    """Record the thread each `measure` of slot ``slot``'s tracker runs in (appended per
    call to the returned list)."""
    where: list[str] = []
    measure = tracker.trackers[slot].measure

    def recorded(*args: Any, **kwargs: Any) -> Any:
        where.append(threading.current_thread().name.split("_")[0])
        return measure(*args, **kwargs)

    tracker.trackers[slot].measure = recorded  # type: ignore[method-assign]
    return where


def test_the_second_hand_runs_in_its_own_thread_with_the_same_outputs() -> None:
    """Over a crossing of two skin ellipses the right hand's tracker measures in the
    tracker's own thread on every frame it measures (the left hand's found too), and
    every frame's outputs equal those of the tracker measuring the hands one after the
    other."""
    together, alone = BimanualTracker(RIG, threads=True), BimanualTracker(RIG, threads=False)
    where = _where_measured(together, 1)
    for k in range(26):
        frame = _frame(k, _crossing(k))
        assert _outputs(together.observe(frame)) == _outputs(alone.observe(frame)), k
    assert len(where) >= 20 and set(where) == {"bimanual-hand"}, where


def _adaptations(tracker: BimanualTracker) -> list[str]:
    """Record the thread each adaptation of the shared skin models runs in."""
    where: list[str] = []
    for view in tracker.trackers[0].views:
        update = view.skin.update

        def recorded(*args: Any, _u: Any = update, **kwargs: Any) -> Any:
            where.append(threading.current_thread().name.split("_")[0])
            return _u(*args, **kwargs)

        view.skin.update = recorded  # type: ignore[method-assign]
    return where


def test_hands_of_two_sizes_apart_are_measured_at_once_on_adaptation_frames() -> None:
    """Two hands of different sizes apart (wave and pinch, rendered at 0.17 and 0.20 m,
    each tracker's model of its hand's size): the skin models adapt from both hands
    while the right hand is measured in the tracker's own thread on every frame both are
    measured (before, frames whose skin adapted measured them one after the other), and
    every frame's tips, palms and flags equal those of the hands measured one after the
    other, as do the skin models in the end."""
    lengths = (0.17, 0.20)
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    together = BimanualTracker(RIG, models=models, threads=True)
    alone = BimanualTracker(RIG, models=models, threads=False)
    where = _where_measured(together, 1)
    adapted = _adaptations(together)
    at_once_adapting = []
    cfg = RenderConfig(sequence="wave_and_pinch", frames=14, seed=7, hand_lengths=lengths)
    with BimanualSource(cfg) as src:
        for k, fr in enumerate(src):
            frame = fr.without_truth()
            before = (len(where), len(adapted))
            assert _outputs(together.observe(frame)) == _outputs(alone.observe(frame)), k
            if len(where) > before[0]:  # both hands measured (the right one's tracker ran)
                assert where[-1] == "bimanual-hand", (k, where)
                if len(adapted) > before[1]:
                    at_once_adapting.append(k)
    for a, b in zip(together.trackers[0].views, alone.trackers[0].views, strict=True):
        assert np.array_equal(a.skin.lut, b.skin.lut)
    assert len(at_once_adapting) >= 3, at_once_adapting
    assert set(adapted) == {"MainThread"}, adapted  # after both hands, in the caller's


def test_the_two_hands_regions_are_found_at_the_same_time() -> None:
    """Once both hands are tracked, each hand's first region of a frame waits for the
    other hand's to begin (a barrier of the two threads): it passes (no lock keeps one
    hand's region out while the other's is found), and each region is found with its
    own hand's tip radius (the two models differ in size)."""
    models = (HandModel.default("left", 0.16), HandModel.default("right", 0.21))
    tracker = BimanualTracker(RIG, models=models, threads=True)
    for k in range(4):
        tracker.observe(_frame(k, _crossing(k)))
    assert all(s.tracked for s in tracker.slots)
    barrier = threading.Barrier(2, timeout=20.0)
    radii: dict[str, list[float]] = {}
    for view in tracker.trackers[0].views:
        region = view.region

        def met(*args: Any, _r: Any = region, **kwargs: Any) -> Any:
            name = threading.current_thread().name.split("_")[0]
            if name not in radii:
                barrier.wait()  # BrokenBarrierError: the other hand never began
            radii.setdefault(name, []).append(float(args[5]))
            return _r(*args, **kwargs)

        view.region = met  # type: ignore[method-assign]
    tracker.observe(_frame(4, _crossing(4)))
    own = [float(np.max(m.finger_radii)) for m in models]
    assert set(radii["MainThread"]) == {own[0]} and set(radii["bimanual-hand"]) == {own[1]}


def test_a_tracker_adapting_later_leaves_the_skin_as_measure_would() -> None:
    """`HandTracker.measure` with ``adapt=False`` followed by `HandTracker.adapt_skin` on
    its observation adapts the skin model as `measure` with ``adapt=True`` does."""
    cfg = RenderConfig(sequence="wave_and_pinch", frames=8, seed=7, only_hand="right")
    now, later = HandTracker(RIG), HandTracker(RIG)
    adapted = 0
    with BimanualSource(cfg) as src:
        for fr in src:
            frame = fr.without_truth()
            found = []
            for tr in (now, later):
                tr.count_frame()
                found.append(
                    [
                        tr.views[k].blobs(img, fr.index + 1)
                        for k, img in enumerate((frame.left, frame.right))
                    ]
                )
            if not (found[0][0] and found[0][1]):
                continue
            a = now.measure(
                frame.left, frame.right, found[0][0][0], found[0][1][0], fr.index, fr.timestamp
            )
            b = later.measure(
                frame.left,
                frame.right,
                found[1][0][0],
                found[1][1][0],
                fr.index,
                fr.timestamp,
                adapt=False,
            )
            assert "adapt" not in b.timings
            later.adapt_skin(b)
            assert _outputs_one(a) == _outputs_one(b)
            assert ("adapt" in a.timings) == ("adapt" in b.timings)
            adapted += "adapt" in a.timings
            for va, vb in zip(now.views, later.views, strict=True):
                assert np.array_equal(va.skin.lut, vb.skin.lut)
    assert adapted >= 2, adapted


def _outputs_one(h: Any) -> tuple[Any, ...]:
    return (h.has_hand, h.flags, np.asarray(h.palm_pose).tobytes(), h.tips.tobytes())


def test_the_two_hand_loop_config_says_whether_the_hands_are_measured_at_once() -> None:
    """`BimanualLoopConfig.threads` (off by default) is read back from its record, and
    refused when not a bool."""
    assert BimanualLoopConfig().threads is False
    on = BimanualLoopConfig(threads=True)
    assert BimanualLoopConfig.from_record(on.to_record()) == on
    assert BimanualLoopConfig.from_record({}).threads is False
    with pytest.raises(ConfigError, match="threads"):
        BimanualLoopConfig.from_record({"threads": "yes"})


def test_a_closed_tracker_measures_the_hands_one_after_the_other() -> None:
    """`BimanualTracker.close` stops its thread: the right hand is measured in the
    caller's thread from then on, with the same outputs; closing again does nothing."""
    together, alone = BimanualTracker(RIG, threads=True), BimanualTracker(RIG, threads=False)
    where = _where_measured(together, 1)
    for k in range(8):
        frame = _frame(k, _crossing(k))
        if k == 4:
            together.close()
            together.close()
            assert set(where) == {"bimanual-hand"}, where
            where.clear()
        assert _outputs(together.observe(frame)) == _outputs(alone.observe(frame)), k
    assert len(where) >= 3 and set(where) == {"MainThread"}, where
