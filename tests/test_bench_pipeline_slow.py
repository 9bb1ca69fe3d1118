"""bench_pipeline's clock of the slow frames: which stages the frames at or above the p95
latency spend more in than the others (the two-hand loop's p95 is issue 18's goal)."""

from __future__ import annotations

from types import ModuleType, SimpleNamespace

import numpy as np
import pytest
from conftest import load_benchmark

from handbridge.errors import ConfigError


def _bench() -> ModuleType:
    return load_benchmark("bench_pipeline")


def test_the_stage_of_the_slow_frames_comes_first() -> None:
    bench = _bench()
    n = 40
    lat = np.full(n, 0.020)
    lat[[7, 23]] = 0.045  # the two slow frames (5 % of 40)
    clocks = [{"track.contours": 0.004, "retarget": 0.002} for _ in range(n)]
    for i in (7, 23):
        clocks[i]["track.model_fit"] = 0.025  # only the slow frames fit again
    rows = bench.slow_frame_clock(lat, clocks)
    assert rows[0][0] == "track.model_fit"
    _, slow, mean = rows[0]
    assert slow == pytest.approx(0.025)
    assert mean == pytest.approx(0.025 * 2 / n)  # absent elsewhere: 0 there
    others = {r[0]: r for r in rows[1:]}
    assert others["retarget"][1] == pytest.approx(0.002)
    assert others["retarget"][2] == pytest.approx(0.002)


def test_run_timed_records_each_frames_stage_clock() -> None:
    bench = _bench()
    frames = [
        SimpleNamespace(
            latency=0.01 * (k + 1),
            timings={"wait": 1.0, "track": 0.008, "retarget": 0.002, "sinks": 1.0},
            observation=SimpleNamespace(timings={"model_fit": 0.005 * k, "total": 0.008}),
        )
        for k in range(3)
    ]
    pipe = SimpleNamespace(run=lambda: iter(frames))
    clocks: list[dict[str, float]] = []
    lat, cpu = bench.run_timed(pipe, clocks)
    assert np.allclose(lat, [0.01, 0.02, 0.03]) and len(cpu) == 3
    assert clocks[2] == {"track": 0.008, "retarget": 0.002, "track.model_fit": 0.010}


def test_a_clock_per_frame_or_a_clear_error() -> None:
    bench = _bench()
    with pytest.raises(ConfigError, match="one clock per frame"):
        bench.slow_frame_clock(np.ones(3), [{"track": 1.0}])
