"""The two hands measured at once (`BimanualTracker(threads=True)`): the second hand in a
thread of its own on frames where neither hand adapts the shared skin model, with the
same outputs as one after the other; the shared views' tip radius set and used under
the trackers' lock."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from test_bimanual import RIG, _frame

from handbridge.vision.bimanual import BimanualTracker
from handbridge.vision.tracker import HandTracker


def _crossing(k: int) -> list[tuple[float, float, float] | None]:
    """Two skin ellipses that near each other and cross (one behind the other)."""
    return [(0.15 - 0.012 * k, 0.0, 0.50), (-0.15 + 0.012 * k, 0.01, 0.56)]


def _outputs(obs: Any) -> list[tuple[Any, ...]]:
    return [
        (h.has_hand, h.track_id, h.flags, np.asarray(h.palm_pose).tobytes(), h.tips.tobytes())
        for h in obs.hands
    ]


def test_the_second_hand_runs_in_its_own_thread_with_the_same_outputs() -> None:
    """Over a crossing (the hands near each other: no skin adaptation on those frames)
    the right hand's tracker measures in the tracker's own thread on some frames (in
    the caller's on the others), and every frame's outputs equal those of the tracker
    measuring the hands one after the other."""
    together, alone = BimanualTracker(RIG, threads=True), BimanualTracker(RIG, threads=False)
    where: list[str] = []
    measure = together.trackers[1].measure

    def recorded(*args: Any, **kwargs: Any) -> Any:
        where.append(threading.current_thread().name)
        return measure(*args, **kwargs)

    together.trackers[1].measure = recorded  # type: ignore[method-assign]
    for k in range(26):
        frame = _frame(k, _crossing(k))
        assert _outputs(together.observe(frame)) == _outputs(alone.observe(frame)), k
    threads = {name.split("_")[0] for name in where}
    assert "bimanual-hand" in threads and "MainThread" in threads, where


def test_the_shared_views_tip_radius_is_set_and_used_under_the_lock() -> None:
    """Each tracker of the pair sets the shared views' tip radius and finds the hand's
    region and palm rim (which use it) only while it holds its ``view_lock``."""
    tracker = BimanualTracker(RIG, threads=True)
    lock = threading.Lock()  # one lock for all, as the pair's own
    held = threading.local()  # whether the calling thread holds it
    calls: list[tuple[str, bool]] = []

    class Recording:
        def __enter__(self) -> None:
            lock.acquire()
            held.now = True

        def __exit__(self, *exc: object) -> None:
            held.now = False
            lock.release()

    views = tracker.trackers[0].views
    for name in ("set_tip_radius", "region", "palm_rim"):
        for v in views:
            method = getattr(v, name)

            def wrapped(*a: Any, _m: Any = method, _n: str = name, **kw: Any) -> Any:
                calls.append((_n, getattr(held, "now", False)))
                return _m(*a, **kw)

            setattr(v, name, wrapped)
    trackers: list[HandTracker] = [*tracker.trackers, *tracker.sides.spares]
    assert all(t.views is views for t in trackers)
    for t in trackers:
        t.view_lock = Recording()  # type: ignore[assignment]
    for k in range(6):
        tracker.observe(_frame(k, _crossing(k)))
    assert {n for n, _ in calls} == {"set_tip_radius", "region", "palm_rim"}, calls
    assert all(h for _, h in calls), calls
