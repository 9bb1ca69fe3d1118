"""Two-hand captures: per-hand topics, a bit-exact replay, and what a replay refuses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import RecordingError
from handbridge.io.capture import CaptureReader, CaptureWriter
from handbridge.io.capture_pair import (
    PairCaptureSink,
    open_pair_capture,
    pair_commands,
    pair_loop_from_capture,
    replay_pair,
    topic,
)


@pytest.fixture(scope="module")
def pair_capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    require_menagerie()
    from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
    from handbridge.render.bimanual import BimanualSource

    loop = BimanualLoop(BimanualLoopConfig(robot="allegro", scene="empty", simulate=False))
    path = tmp_path_factory.mktemp("pair") / "pair.mcap"
    source = BimanualSource(sequence="wave_and_pinch", frames=6, rig=loop.rig)
    list(loop.pipeline(source, [PairCaptureSink(open_pair_capture(path, loop))]).run())
    return path


def test_a_two_hand_capture_replays_bit_exactly(pair_capture: Path) -> None:
    reader = CaptureReader(pair_capture)
    assert reader.summary.counts[topic("command", "left")] == 6
    assert reader.summary.counts[topic("command", "right")] == 6
    pairs = list(pair_commands(reader))
    assert [(a.robot, b.robot) for a, b in pairs[:1]] == [("allegro_left", "allegro_right")]
    assert all(b.base_pose.shape == (7,) for _, b in pairs)
    out = replay_pair(pair_capture)
    assert out.exact and out.compared == 6 and out.max_abs_difference == 0.0


def test_a_two_hand_capture_exports_both_hands_actions(pair_capture: Path, tmp_path: Path) -> None:
    import h5py

    from handbridge.io.export_pair import export_pair_hdf5

    summary = export_pair_hdf5([pair_capture], tmp_path / "d.hdf5")
    assert summary.samples == 6 and summary.robot == "allegro_left+allegro_right"
    pairs = list(pair_commands(CaptureReader(pair_capture)))
    with h5py.File(tmp_path / "d.hdf5") as f:
        actions = f["data/demo_0/actions"][()]
        names = [n.decode() for n in f["robot/action_names"][()]]
        assert actions.shape == (6, 2 * (6 + 16)) and len(names) == actions.shape[1]
        assert names[0] == "left/base_x" and names[22] == "right/base_x"
        np.testing.assert_array_equal(actions[:, 6:22], [a.q for a, _ in pairs])
        np.testing.assert_array_equal(actions[:, 28:], [b.q for _, b in pairs])
        assert f["data/demo_0/obs/fingertips"].shape == (6, 2, 5, 3)
        assert "model_xml" in f["robot/left"] and "model_xml" in f["robot/right"]


def test_a_one_hand_capture_is_not_a_pair(tmp_path: Path) -> None:
    path = tmp_path / "one.mcap"
    CaptureWriter(path, {"robot": "allegro_right"}).close()
    with pytest.raises(RecordingError, match="holds one hand, not two"):
        pair_loop_from_capture(CaptureReader(path))


def test_a_two_hand_capture_exports_to_lerobot(pair_capture: Path, tmp_path: Path) -> None:
    pytest.importorskip("pyarrow", reason="optional resource missing: pyarrow (datasets extra)")
    import json

    import pyarrow.parquet as pq

    from handbridge.io.lerobot import LeRobotConfig, export_lerobot

    out = tmp_path / "ds"
    export_lerobot([pair_capture], out, config=LeRobotConfig(fps=15, videos=False))
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.state"]["shape"] == [84]
    assert info["features"]["observation.hand_valid"]["shape"] == [2]
    assert info["features"]["action"]["shape"] == [44]
    table = pq.read_table(next((out / "data").glob("*/*.parquet")))
    pairs = list(pair_commands(CaptureReader(pair_capture)))
    action = np.array(table.column("action").to_pylist(), dtype=np.float32)
    np.testing.assert_array_equal(action[:, 28:], np.array([b.q for _, b in pairs], np.float32))
