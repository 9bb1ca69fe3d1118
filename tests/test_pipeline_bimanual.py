"""The two-hand loop on rendered frames: both robots driven, nothing penetrates, a hand
that never appears only holds its own robot."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
from handbridge.retarget.pair_guard import PairGuard


@pytest.fixture(scope="module")
def loop() -> BimanualLoop:
    require_menagerie()
    return BimanualLoop(BimanualLoopConfig(robot="allegro", scene="empty"))


def _run(loop: BimanualLoop, frames: int, **kw: object) -> list:
    from handbridge.render.bimanual import BimanualSource

    loop.reset()
    source = BimanualSource(frames=frames, rig=loop.rig, **kw)
    return list(loop.pipeline(source).run())


def test_both_hands_drive_both_robots_safely(loop: BimanualLoop, tmp_path: Path) -> None:
    results = _run(loop, 8, sequence="wave_and_pinch", seed=3)
    judge = PairGuard(loop.pair.robots, loop.pair.guard.settings)
    tol = judge.settings.penetration_tolerance
    for r in results:
        q = [c.q for c in r.command.commands]
        roots = np.stack([c.base_pose for c in r.command.commands])
        assert judge.within_limits(q)
        assert judge.penetration(q, roots).deepest <= tol
    tracked = [sum(r.safety[h] == "tracking" for r in results) for h in range(2)]
    assert min(tracked) >= 4  # both hands tracked, both robots commanded
    assert [c.robot for c in results[-1].command.commands] == ["allegro_left", "allegro_right"]


def test_a_hand_that_never_appears_holds_only_its_robot(loop: BimanualLoop) -> None:
    results = _run(loop, 6, sequence="wave_and_pinch", only_hand="right")
    assert all(r.poses[0] is None and r.safety[0] != "tracking" for r in results)
    assert all(r.command.commands[0].held for r in results)
    left_q = [r.command.commands[0].q for r in results]
    assert all(np.array_equal(q, left_q[0]) for q in left_q)  # the left robot stays put
    assert sum(r.safety[1] == "tracking" for r in results) >= 3


def test_loop_config_record_is_read_by_the_one_hand_reader() -> None:
    from handbridge.errors import ConfigError
    from handbridge.pipeline import LoopConfig
    from handbridge.pipeline_bimanual import BimanualLoopConfig

    config = BimanualLoopConfig(robot="leap", robot_left="allegro", hand_length=0.2)
    assert BimanualLoopConfig.from_record(config.to_record()) == config
    record = config.to_record()
    # the same checks, word for word, as the one-hand loop's record
    for bad, message in (
        ({"safety": {**record["safety"], "hold_time": "long"}}, "safety values must be numbers"),
        ({"safety": {"hold": 1.0}}, "safety is malformed"),
        ({"robot_left": 3}, "robot_left must be a string, got 3"),
        ({"method": None}, "method must be a string, got None"),
        ({"hands": 2}, "has unknown keys ['hands']"),
        ({"safety": None}, "safety must be an object, got None"),
    ):
        with pytest.raises(ConfigError, match="^two-hand loop config " + re.escape(message)):
            BimanualLoopConfig.from_record({**record, **bad})
    with pytest.raises(ConfigError, match=r"^loop config safety values must be numbers"):
        one = LoopConfig().to_record()
        LoopConfig.from_record({**one, "safety": {**one["safety"], "hold_time": "long"}})
    with pytest.raises(ConfigError, match="two-hand loop config must be a JSON object, got list"):
        BimanualLoopConfig.from_record([])
