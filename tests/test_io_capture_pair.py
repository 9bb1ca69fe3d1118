"""Two-hand captures: per-hand topics, a bit-exact replay, and what a replay refuses."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import require_menagerie

from handbridge.errors import RecordingError
from handbridge.io.capture_pair import (
    PairCaptureSink,
    open_pair_capture,
    pair_commands,
    pair_loop_from_capture,
    replay_pair,
    topic,
)
from handbridge.io.recorder import CaptureReader, CaptureWriter


def test_a_two_hand_capture_replays_bit_exactly(tmp_path: Path) -> None:
    require_menagerie()
    from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
    from handbridge.render.bimanual import BimanualSource

    loop = BimanualLoop(BimanualLoopConfig(robot="allegro", scene="empty", simulate=False))
    path = tmp_path / "pair.mcap"
    source = BimanualSource(sequence="wave_and_pinch", frames=6, rig=loop.rig)
    list(loop.pipeline(source, [PairCaptureSink(open_pair_capture(path, loop))]).run())
    reader = CaptureReader(path)
    assert reader.summary.counts[topic("command", "left")] == 6
    assert reader.summary.counts[topic("command", "right")] == 6
    pairs = list(pair_commands(reader))
    assert [(a.robot, b.robot) for a, b in pairs[:1]] == [("allegro_left", "allegro_right")]
    assert all(b.base_pose.shape == (7,) for _, b in pairs)
    out = replay_pair(path)
    assert out.exact and out.compared == 6 and out.max_abs_difference == 0.0


def test_a_one_hand_capture_is_not_a_pair(tmp_path: Path) -> None:
    path = tmp_path / "one.mcap"
    CaptureWriter(path, {"robot": "allegro_right"}).close()
    with pytest.raises(RecordingError, match="holds one hand, not two"):
        pair_loop_from_capture(CaptureReader(path))
