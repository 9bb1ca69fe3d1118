"""LeRobot v3.0 export: the layout and schema checked file by file, stats against the data,
videos decoded and counted, append, and the refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import RecordingError
from handbridge.hand import HandModel
from handbridge.io.capture import (
    TOPIC_COMMAND,
    TOPIC_OBSERVATION,
    TOPIC_POSE,
    CaptureConfig,
    CaptureWriter,
)
from handbridge.retarget.command import RobotCommand
from handbridge.stereo.frame import StereoFrame
from handbridge.vision.observation import HandObservation

pa = pytest.importorskip("pyarrow", reason="optional resource: pyarrow (the [datasets] extra)")
pq = pytest.importorskip("pyarrow.parquet", reason="optional resource: pyarrow ([datasets])")
av = pytest.importorskip("av", reason="optional resource: PyAV (the [datasets] extra)")

from handbridge.io.lerobot import (  # noqa: E402 (after the optional-import skips)
    LeRobotConfig,
    export_lerobot,
    state_names,
)
from handbridge.io.video_encoder import video_frame_count  # noqa: E402

JOINTS = ("j0", "j1", "j2", "j3")
W, H = 64, 48


def _image(i: int, side: int) -> np.ndarray:
    """A smooth BGR test picture that changes from frame to frame."""
    y, x = np.mgrid[0:H, 0:W]
    img = np.stack([(x * 3 + i * 9) % 256, (y * 4 + side * 60) % 256, np.full_like(x, 40 + i)], 2)
    return img.astype(np.uint8)


def make_capture(
    path: Path,
    n: int,
    robot: str = "fake_robot",
    lost: tuple[int, ...] = (),
    images: bool = True,
    source: str = "pinch_grasp",
    fps: float = 15.0,
) -> list[RobotCommand]:
    """A capture with camera images, observations, poses and commands (n frames)."""
    rng = np.random.default_rng(len(path.name) + n)
    model = HandModel.default()
    commands = []
    meta = {"side": "right", "source": source, "robot_model": "fake_model"}
    with CaptureWriter(path, meta, CaptureConfig(flush_interval=1e9, images=images)) as w:
        for i in range(n):
            t = i / fps
            w.write_frame(StereoFrame(_image(i, 0), _image(i, 1), t, t, i))
            if i in lost:
                w.write_value(TOPIC_OBSERVATION, HandObservation.no_hand(i, t), t, i)
            else:
                pose = model.random_pose(rng)
                w.write_value(TOPIC_POSE, pose, t, i)
                obs = HandObservation(
                    i, t, True, 0, "right", rng.normal(size=(5, 3)) * 0.05, np.ones(5, bool),
                    np.ones(5), pose.wrist_pose,
                )  # fmt: skip
                w.write_value(TOPIC_OBSERVATION, obs, t, i)
            c = RobotCommand(robot, JOINTS, rng.normal(size=4), np.zeros(2), 0.01, True, i in lost)
            c = RobotCommand(robot, JOINTS, c.q, c.tip_errors, 0.01, True, i in lost, index=i)
            commands.append(c)
            w.write_value(TOPIC_COMMAND, c, t, i)
    return commands


def _column(table: pa.Table, key: str) -> np.ndarray:
    col = table.column(key).combine_chunks()
    if isinstance(col.type, pa.FixedSizeListType):
        return col.flatten().to_numpy().reshape(len(col), -1)
    return col.to_numpy(zero_copy_only=False)


def _decoded_frames(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


def test_layout_schema_stats_and_videos(tmp_path: Path) -> None:
    a = make_capture(tmp_path / "a.mcap", 9, lost=(0, 4, 5))
    b = make_capture(tmp_path / "b.mcap", 6)
    out = tmp_path / "ds"
    summary = export_lerobot([tmp_path / "a.mcap", tmp_path / "b.mcap"], out)
    assert (summary.episodes, summary.frames, summary.fps) == (2, 15, 15)
    assert not (tmp_path / "ds.part").exists()

    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 15, 1)
    assert info["fps"] == 15 and info["robot_type"] == "fake_robot"
    assert info["chunks_size"] == 1000 and info["splits"] == {"train": "0:2"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    f = info["features"]
    assert f["observation.state"] == {"dtype": "float32", "shape": [42], "names": state_names()}
    assert f["action"] == {"dtype": "float32", "shape": [4], "names": list(JOINTS)}
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert f[key]["shape"] == [1]
    for side in ("left", "right"):
        v = f[f"observation.images.{side}"]
        assert v["dtype"] == "video" and v["shape"] == [H, W, 3]
        assert v["names"] == ["height", "width", "channels"]
        assert v["info"]["video.codec"] == "h264" and v["info"]["video.fps"] == 15
    hb = json.loads((out / "meta/handbridge.json").read_text())
    assert (hb["robot"], hb["robot_model"], hb["joint_names"]) == (
        "fake_robot",
        "fake_model",
        list(JOINTS),
    )
    assert [e["capture"] for e in hb["episodes"]] == ["a.mcap", "b.mcap"]

    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    types = {name: data.schema.field(name).type for name in data.schema.names}
    assert types["observation.state"] == pa.list_(pa.float32(), 42)
    assert types["action"] == pa.list_(pa.float32(), 4)
    assert types["observation.hand_valid"] == pa.bool_()
    assert types["timestamp"] == pa.float32()
    for key in ("frame_index", "episode_index", "index", "task_index"):
        assert types[key] == pa.int64()
    assert set(types) == {k for k, v in f.items() if v["dtype"] != "video"}
    assert _column(data, "index").tolist() == list(range(15))
    assert _column(data, "episode_index").tolist() == [0] * 9 + [1] * 6
    assert _column(data, "frame_index").tolist() == [*range(9), *range(6)]
    assert np.allclose(_column(data, "timestamp")[:9], np.arange(9) / 15, atol=1e-6)
    action = _column(data, "action")
    want = np.stack([c.q for c in a + b]).astype(np.float32)
    assert np.array_equal(action, want)
    valid = _column(data, "observation.hand_valid")
    assert valid[:9].tolist() == [i not in (0, 4, 5) for i in range(9)]
    state = _column(data, "observation.state")
    assert np.isfinite(state).all(), "a dataset holds no NaN"
    assert np.array_equal(state[0], state[1]), "before the first hand: the first pose"
    assert np.array_equal(state[4], state[3]) and np.array_equal(state[5], state[3])
    assert np.allclose(np.linalg.norm(state[:, 3:7], axis=1), 1, atol=1e-6)
    assert (state[:, 3] >= 0).all()

    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in episodes] == [0, 1]
    assert [(e["dataset_from_index"], e["dataset_to_index"]) for e in episodes] == [
        (0, 9),
        (9, 15),
    ]
    assert [e["length"] for e in episodes] == [9, 6]
    assert episodes[0]["tasks"] == ["pinch_grasp"]
    key = "videos/observation.images.left"
    assert [e[f"{key}/from_timestamp"] for e in episodes] == [0.0, 9 / 15]
    assert [e[f"{key}/to_timestamp"] for e in episodes] == [9 / 15, 15 / 15]
    assert episodes[1]["data/file_index"] == 0 and episodes[1][f"{key}/chunk_index"] == 0
    assert np.allclose(episodes[1]["stats/action/mean"], want[9:].mean(axis=0), atol=1e-6)

    tasks = pq.read_table(out / "meta/tasks.parquet")
    assert tasks.to_pydict() == {"task_index": [0], "task": ["pinch_grasp"]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]

    stats = json.loads((out / "meta/stats.json").read_text())
    for name, values in (("action", action), ("observation.state", state)):
        s = stats[name]
        assert s["count"] == [15]
        assert np.allclose(s["min"], values.min(0)) and np.allclose(s["max"], values.max(0))
        assert np.allclose(s["mean"], values.mean(0), atol=1e-6)
        assert np.allclose(s["std"], values.std(0), atol=1e-6)
        assert np.allclose(s["q50"], np.quantile(values.astype(np.float64), 0.5, axis=0))
        for q in ("q01", "q10", "q50", "q90", "q99"):
            assert len(s[q]) == values.shape[1]
    assert stats["observation.hand_valid"]["mean"] == pytest.approx([12 / 15])

    for side in ("left", "right"):
        path = out / f"videos/observation.images.{side}/chunk-000/file-000.mp4"
        assert video_frame_count(path) == data.num_rows
        frames = _decoded_frames(path)
        source = _image(7, 0 if side == "left" else 1)[:, :, ::-1]  # frame 7 of a, RGB
        assert np.abs(frames[7].astype(int) - source).mean() < 3, "H.264, visually lossless"
        s = stats[f"observation.images.{side}"]
        assert np.array(s["mean"]).shape == (3, 1, 1) and s["count"] == [15]
        decoded = np.stack(frames).reshape(-1, 3) / 255.0
        assert np.allclose(np.array(s["mean"]).ravel(), decoded.mean(0), atol=0.02)
        assert (np.array(s["min"]) <= np.array(s["q50"])).all()
        assert (np.array(s["q50"]) <= np.array(s["max"])).all()


def test_append_adds_episodes_and_refuses_another_robot(tmp_path: Path) -> None:
    make_capture(tmp_path / "a.mcap", 5)
    make_capture(tmp_path / "b.mcap", 4, source="waving")
    make_capture(tmp_path / "other.mcap", 4, robot="other_robot")
    out = tmp_path / "ds"
    export_lerobot([tmp_path / "a.mcap"], out)
    summary = export_lerobot([tmp_path / "b.mcap"], out, append=True)
    assert (summary.total_episodes, summary.total_frames, summary.appended) == (2, 9, True)
    info = json.loads((out / "meta/info.json").read_text())
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 9, 2)
    second = pq.read_table(out / "data/chunk-000/file-001.parquet")
    assert _column(second, "index").tolist() == list(range(5, 9))
    assert _column(second, "episode_index").tolist() == [1] * 4
    assert _column(second, "task_index").tolist() == [1] * 4
    ep = pq.read_table(out / "meta/episodes/chunk-000/file-001.parquet").to_pylist()[0]
    assert (ep["dataset_from_index"], ep["dataset_to_index"], ep["data/file_index"]) == (5, 9, 1)
    assert ep["videos/observation.images.left/from_timestamp"] == 0.0
    video = out / "videos/observation.images.left/chunk-000/file-001.mp4"
    assert video_frame_count(video) == 4
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()
    assert tasks == {"task_index": [0, 1], "task": ["pinch_grasp", "waving"]}
    stats = json.loads((out / "meta/stats.json").read_text())
    assert stats["index"]["count"] == [9] and stats["index"]["max"] == [8]
    assert stats["observation.images.left"]["count"] == [9]

    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(RecordingError, match=r"holds robot 'fake_robot'.*one robot"):
        export_lerobot([tmp_path / "other.mcap"], out, append=True)
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert before == after, "a refused append changes nothing"
    with pytest.raises(RecordingError, match=r"exported at 30 fps but dataset .* runs at 15"):
        export_lerobot([tmp_path / "b.mcap"], out, append=True, config=LeRobotConfig(fps=30))
    make_capture(tmp_path / "fast.mcap", 4, fps=30.0)
    with pytest.raises(RecordingError, match=r"captured at 30 fps but dataset .* runs at 15"):
        export_lerobot([tmp_path / "fast.mcap"], out, append=True)


def test_refusals_and_captures_without_images(tmp_path: Path) -> None:
    make_capture(tmp_path / "a.mcap", 4)
    make_capture(tmp_path / "noimg.mcap", 4, images=False)
    make_capture(tmp_path / "fast.mcap", 4, fps=30.0)
    out = tmp_path / "ds"
    with pytest.raises(RecordingError, match="no captures"):
        export_lerobot([], out)
    with pytest.raises(RecordingError, match="holds no camera images"):
        export_lerobot([tmp_path / "a.mcap", tmp_path / "noimg.mcap"], out)
    with pytest.raises(RecordingError, match="runs at 30 fps"):
        export_lerobot([tmp_path / "a.mcap", tmp_path / "fast.mcap"], out)
    with pytest.raises(RecordingError, match="does not exist"):
        export_lerobot([tmp_path / "a.mcap"], out, append=True)
    assert not out.exists() and not (tmp_path / "ds.part").exists()
    summary = export_lerobot([tmp_path / "noimg.mcap"], out)
    info = json.loads((out / "meta/info.json").read_text())
    assert info["video_path"] is None and "observation.images.left" not in info["features"]
    assert summary.frames == 4
    with pytest.raises(RecordingError, match="already exists"):
        export_lerobot([tmp_path / "noimg.mcap"], out)
    with pytest.raises(RecordingError, match=r"lacks the dataset's features|no camera images"):
        video_ds = tmp_path / "vds"
        export_lerobot([tmp_path / "a.mcap"], video_ds)
        export_lerobot([tmp_path / "noimg.mcap"], video_ds, append=True)
    export_lerobot([tmp_path / "a.mcap"], out, overwrite=True)
    assert json.loads((out / "meta/info.json").read_text())["video_path"] is not None


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from handbridge.cli import main

    make_capture(tmp_path / "a.mcap", 4)
    out = str(tmp_path / "ds")
    assert main(["export", str(tmp_path / "a.mcap"), "--format", "lerobot", "--out", out]) == 0
    assert "(LeRobot v3.0): 1 episodes, 4 frames" in capsys.readouterr().out
    code = main(["export", str(tmp_path / "a.mcap"), "--format", "lerobot", "--out", out,
                 "--append", "--json", "--task", "pick"])  # fmt: skip
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["total_episodes"], result["total_frames"]) == (2, 8)
    assert main(["export", str(tmp_path / "a.mcap"), "--out", out + ".h5", "--append"]) == 1
    assert "--append applies to --format lerobot" in capsys.readouterr().err


def test_a_floating_robot_root_joins_action_and_state(tmp_path: Path) -> None:
    """A pick capture (commands with a base pose, simulated states with the root): the
    action is the root's 6-DoF then the joints, the state ends with the simulated root
    and joints, all named in info.json; a fixed-base capture cannot join that dataset."""
    from handbridge.io.capture import TOPIC_STATE
    from handbridge.io.export import BASE_ACTIONS, base_actions
    from handbridge.sim.state import SimState
    from handbridge.transforms import quat_from_matrix

    rng = np.random.default_rng(7)
    model = HandModel.default()
    n = 6
    path = tmp_path / "pick.mcap"
    commands, states = [], []
    meta = {"side": "right", "source": "pick_and_lift", "robot_model": "fake_model"}
    with CaptureWriter(path, meta, CaptureConfig(flush_interval=1e9, images=False)) as w:
        for i in range(n):
            t = i / 15.0
            w.write_frame(StereoFrame(_image(i, 0), _image(i, 1), t, t, i))
            pose = model.random_pose(rng)
            w.write_value(TOPIC_POSE, pose, t, i)
            obs = HandObservation(
                i, t, True, 0, "right", rng.normal(size=(5, 3)) * 0.05, np.ones(5, bool),
                np.ones(5), pose.wrist_pose,
            )  # fmt: skip
            w.write_value(TOPIC_OBSERVATION, obs, t, i)
            quat = np.asarray(quat_from_matrix(pose.wrist_pose[:3, :3]))
            base = np.concatenate([[0.1 * i, 0.0, 0.6], quat])
            c = RobotCommand(
                "fake_robot", JOINTS, rng.normal(size=4), np.zeros(2), 0.01, True, index=i,
                base_pose=base,
            )  # fmt: skip
            root = np.concatenate([[0.1 * i + 0.001, 0.0, 0.6], quat])
            s = SimState(
                t, i, "fake_robot", JOINTS, rng.normal(size=4), np.zeros(4), c.q, base_pose=root
            )
            commands.append(c)
            states.append(s)
            w.write_value(TOPIC_COMMAND, c, t, i)
            w.write_value(TOPIC_STATE, s, t, i)
    out = tmp_path / "ds"
    export_lerobot([path], out)
    f = json.loads((out / "meta/info.json").read_text())["features"]
    assert f["action"]["names"] == [*BASE_ACTIONS, *JOINTS]
    assert f["action"]["shape"] == [10]
    robot = [f"robot.{name}" for name in (*BASE_ACTIONS, *JOINTS)]
    assert f["observation.state"]["names"] == [*state_names(), *robot] == state_names(JOINTS)
    assert f["observation.state"]["shape"] == [42 + 10]
    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    action = _column(data, "action")
    want = np.hstack([base_actions(np.stack([c.base_pose for c in commands])),
                      np.stack([c.q for c in commands])])  # fmt: skip
    np.testing.assert_allclose(action, want.astype(np.float32), rtol=0, atol=0)
    state = _column(data, "observation.state")
    np.testing.assert_allclose(
        state[:, 42:48], base_actions(np.stack([s.base_pose for s in states])), atol=1e-6
    )
    np.testing.assert_allclose(state[:, 48:], np.stack([s.qpos for s in states]), atol=1e-6)
    assert abs(float(state[1, 42]) - 0.101) < 1e-6  # the simulated root, not the target

    make_capture(tmp_path / "fixed.mcap", 4)
    with pytest.raises(RecordingError, match=r"gives feature 'observation\.state'"):
        export_lerobot([tmp_path / "fixed.mcap"], out, append=True)
