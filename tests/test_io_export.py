"""robomimic-style HDF5 export: layout, joins by frame index, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from handbridge.errors import RecordingError
from handbridge.hand import HandModel
from handbridge.io.capture import (
    TOPIC_COMMAND,
    TOPIC_FRAME,
    TOPIC_POSE,
    CaptureConfig,
    CaptureWriter,
)
from handbridge.io.export import export_hdf5
from handbridge.retarget.command import RobotCommand

JOINTS = ("a", "b", "c")


def _capture(path: Path, n: int, robot: str = "fake_robot", lost: tuple[int, ...] = ()) -> list:
    rng = np.random.default_rng(len(path.name) + n)
    model = HandModel.default()
    commands = []
    with CaptureWriter(path, {"side": "right"}, CaptureConfig(flush_interval=1e9)) as w:
        for i in range(n):
            q = rng.normal(size=3)
            c = RobotCommand(robot, JOINTS, q, np.zeros(2), 0.01, True, i in lost, index=i)
            commands.append(c)
            if i not in lost:
                w.write_value(TOPIC_POSE, model.random_pose(rng), i / 15, i)
            w.write_value(TOPIC_COMMAND, c, i / 15, i)
            if i % 4 == 3:
                w.flush()
    return commands


def test_layout_and_values(tmp_path: Path) -> None:
    a = _capture(tmp_path / "a.mcap", 8, lost=(2, 3))
    b = _capture(tmp_path / "b.mcap", 5)
    out = tmp_path / "d.hdf5"
    summary = export_hdf5([tmp_path / "a.mcap", tmp_path / "b.mcap"], out)
    assert (summary.demos, summary.samples) == (2, 13)
    with h5py.File(out) as f:
        data = f["data"]
        assert data.attrs["total"] == 13
        assert json.loads(data.attrs["env_args"])["env_kwargs"]["robot"] == "fake_robot"
        d0 = data["demo_0"]
        assert np.array_equal(d0["actions"][()], np.stack([c.q for c in a]))  # bit-exact
        assert np.array_equal(data["demo_1/actions"][()], np.stack([c.q for c in b]))
        assert d0["obs/hand_valid"][()].tolist() == [i not in (2, 3) for i in range(8)]
        assert np.isnan(d0["obs/human_joint_angles"][2]).all()
        assert np.isfinite(d0["obs/human_joint_angles"][4]).all()
        assert d0["obs/command_held"][()].tolist() == [i in (2, 3) for i in range(8)]
        assert d0["dones"][()].tolist() == [0] * 7 + [1]
        assert np.allclose(d0["timestamps"][()], np.arange(8) / 15)
        assert [n.decode() for n in f["robot/joint_names"][()]] == list(JOINTS)
        assert len(f["hand/joint_names"]) == 20
        # An unknown robot's model is not stored (never looked up as a path).
        assert "model_xml" not in f["robot"]


def test_truncated_capture_exports_its_flushed_part(tmp_path: Path) -> None:
    _capture(tmp_path / "a.mcap", 12)
    data = (tmp_path / "a.mcap").read_bytes()
    # Cut in the middle of the data section (the summary after it repeats the schemas).
    footer = data[-8 - 29 :]  # opcode, length, summary_start, summary_offset_start, crc
    summary_start = int.from_bytes(footer[9:17], "little")
    (tmp_path / "cut.mcap").write_bytes(data[: summary_start // 2])
    summary = export_hdf5([tmp_path / "cut.mcap"], tmp_path / "d.hdf5")
    assert summary.truncated and 0 < summary.samples < 12
    with h5py.File(tmp_path / "d.hdf5") as f:
        assert f["data/demo_0"].attrs["truncated"]


def test_refusals(tmp_path: Path) -> None:
    _capture(tmp_path / "a.mcap", 3)
    _capture(tmp_path / "other.mcap", 3, robot="other_robot")
    with pytest.raises(RecordingError, match="a dataset holds one robot"):
        export_hdf5([tmp_path / "a.mcap", tmp_path / "other.mcap"], tmp_path / "d.hdf5")
    assert not (tmp_path / "d.hdf5").exists(), "nothing half-written"
    with CaptureWriter(tmp_path / "empty.mcap") as w:
        w.write_record(TOPIC_FRAME, {"index": 0}, 0.0, 0)
    with pytest.raises(RecordingError, match="holds no robot commands"):
        export_hdf5([tmp_path / "empty.mcap"], tmp_path / "d.hdf5")
    with pytest.raises(RecordingError, match="no captures"):
        export_hdf5([], tmp_path / "d.hdf5")
    export_hdf5([tmp_path / "a.mcap"], tmp_path / "d.hdf5")
    with pytest.raises(RecordingError, match="already exists"):
        export_hdf5([tmp_path / "a.mcap"], tmp_path / "d.hdf5")
