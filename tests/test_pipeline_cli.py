"""The whole loop through the CLI: demo, record/replay/export, teleop, serve/sim, bad input."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FakeViewer, require_menagerie

from handbridge.cli import main
from handbridge.io.capture import CaptureReader
from handbridge.io.video import count_video_frames

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _robots() -> None:
    require_menagerie()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_demo_writes_a_playable_video_and_tables(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo.mp4"
    code = main(["demo", "--frames", "6", "--panel", "160x120", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert count_video_frames(out) == 6
    for needle in (
        "accuracy vs ground truth",
        "fingertips seen",
        "tracker",
        "latency frame->command",
    ):
        assert needle in text, (needle, text)


def test_demo_json_and_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["demo", "--frames", "3", "--no-video", "--json", "--method", "icp"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["frames"] == 3 and data["latency"]["p95_s"] > 0
    assert set(data["stages"]) >= {"track", "ik", "retarget", "safety", "sim"}
    assert main(["demo", "--sequence", "juggling", "--no-video"]) == 1
    assert "unknown sequence 'juggling'; valid:" in capsys.readouterr().err
    assert main(["demo", "--robot", "r2d2", "--no-video", "--frames", "1"]) == 1
    assert "unknown robot 'r2d2'" in capsys.readouterr().err
    assert main(["demo", "--frames", "0"]) == 1
    assert "--frames must be >= 1" in capsys.readouterr().err


def test_record_replay_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import h5py

    cap = tmp_path / "take.mcap"
    assert (
        main(
            ["record", "--synthetic", "pinch_grasp", "--frames", "12", "--out", str(cap), "--quiet"]
        )
        == 0
    )
    summary = CaptureReader(cap).summary
    assert summary.image_pairs == 12 and summary.counts["/robot/command"] == 12
    assert main(["record", "--synthetic", "waving", "--frames", "2", "--out", str(cap)]) == 1
    assert "already exists" in capsys.readouterr().err
    capsys.readouterr()
    # Replay re-runs the loop on the recorded (PNG) images: every command bit for bit.
    assert main(["replay", str(cap), "--json", "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["exact"] and result["compared"] == result["matched"] == 12
    # Without re-tracking: the recorded commands reproduce the recorded simulator states.
    assert main(["replay", str(cap), "--commands-only", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["exact"] and result["compared"] == 12
    data = tmp_path / "demos.hdf5"
    assert main(["export", str(cap), str(cap), "--out", str(data)]) == 0
    with h5py.File(data) as f:
        assert f["data"].attrs["total"] == 24
        demo = f["data/demo_1"]
        assert demo.attrs["num_samples"] == 12
        assert demo["actions"].shape == (12, len(f["robot/joint_names"]))
        assert demo["obs/human_joint_angles"].shape == (12, 20)
        assert demo["obs/fingertips"].shape == (12, 5, 3)
        assert "<mujoco" in f["robot/model_xml"][()].decode()
        stored = [c.q for c in CaptureReader(cap).commands()]
        assert np.array_equal(demo["actions"][()], np.stack(stored))
    assert main(["export", str(cap), "--out", str(data)]) == 1
    assert "already exists" in capsys.readouterr().err


def test_truncated_capture_replays_what_it_has(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cap = tmp_path / "take.mcap"
    assert (
        main(["record", "--synthetic", "waving", "--frames", "6", "--out", str(cap), "--quiet"])
        == 0
    )
    data = cap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 200])  # the summary and footer are gone
    capsys.readouterr()
    assert main(["replay", str(cut), "--json", "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["exact"] and result["truncated"]
    assert main(["replay", str(tmp_path / "none.mcap")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_teleop_fake_camera_until_it_disconnects(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    video, cap = tmp_path / "t.mp4", tmp_path / "t.mcap"
    code = main(
        [
            "teleop",
            "--fake-camera",
            "--viewer",
            "off",
            "--video",
            str(video),
            "--record",
            str(cap),
            "--quiet",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    # The fake pair plays 45 rendered frames, then "disconnects": a clean end, all kept.
    assert "source ended: the left camera 0 stopped delivering" in text
    assert count_video_frames(video) == 45
    assert CaptureReader(cap).summary.counts["/robot/command"] == 45
    # The capture (PNG images, paired camera times) replays bit for bit.
    assert main(["replay", str(cap), "--json", "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["exact"] and result["compared"] == 45


def test_bad_inputs_give_clear_messages(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "x.mcap")
    assert main(["record", str(tmp_path / "missing.mp4"), "--out", out]) == 1
    assert "does not exist" in capsys.readouterr().err
    assert main(["record", "--out", out]) == 1
    assert "give exactly one input" in capsys.readouterr().err
    assert (
        main(["serve", "--synthetic", "waving", "--bind", "tcp://0.0.0.0:5999", "--frames", "1"])
        == 1
    )
    assert "refusing to publish" in capsys.readouterr().err
    port = _free_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        assert main(["serve", "--synthetic", "waving", "--port", str(port), "--frames", "1"]) == 1
    assert f"port {port} is in use" in capsys.readouterr().err
    assert main(["sim", "--connect", "tcp://10.1.2.3:5556"]) == 1
    assert "refusing to subscribe" in capsys.readouterr().err


def test_serve_and_sim_in_two_processes(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    server = subprocess.Popen(
        [
            sys.executable, "-m", "handbridge", "serve", "--synthetic", "waving", "--frames", "60",
            "--port", str(port), "--realtime", "--wait", "5.0", "--quiet", "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )  # fmt: skip
    try:
        code = main(
            [
                "sim",
                "--connect",
                f"tcp://127.0.0.1:{port}",
                "--frames",
                "15",
                "--idle",
                "20",
                "--json",
            ]
        )
        out, err = server.communicate(timeout=60)
    finally:
        if server.poll() is None:
            server.kill()
    assert code == 0 and server.returncode == 0, err
    stats = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert stats["applied"] == 15 and stats["dropped"] == {}
    # a sanity bound only (a loaded CI machine queues messages); the loopback latency
    # itself is measured by the bridge tests and the benchmarks
    assert 0 <= stats["latency_p95_ms"] < 1000
    assert json.loads(out.strip().splitlines()[-1])["sent"] >= 15


def test_teleop_viewer_follows_the_simulation_until_its_window_closes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import mujoco

    import handbridge.io.viewer as viewer_module

    opened: list[FakeViewer] = []

    def launch(model: object, data: object, on_key: object = None) -> FakeViewer:
        assert isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData)
        assert callable(on_key)  # the clutch key of the floating base
        opened.append(FakeViewer(model, data, frames=12))
        return opened[-1]

    monkeypatch.setattr(viewer_module, "_launch_passive", launch)
    cap = tmp_path / "t.mcap"
    code = main(["teleop", "--fake-camera", "--viewer", "on", "--record", str(cap), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    (view,) = opened
    # one sync per frame while the window was open, each after the simulation stepped
    assert len(view.times) == 12 and np.all(np.diff(view.times) > 0)
    assert view.closed
    assert "source ended: the viewer window was closed" in text
    # the frame that saw the closed window was still recorded; nothing is lost
    assert CaptureReader(cap).summary.counts["/robot/command"] == 13


def test_teleop_viewer_that_cannot_open_says_how_to_run_without(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import handbridge.io.viewer as viewer_module

    def launch(model: object, data: object, on_key: object = None) -> None:
        raise RuntimeError("could not initialize GLFW")

    monkeypatch.setattr(viewer_module, "_launch_passive", launch)
    assert main(["teleop", "--fake-camera", "--viewer", "on", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "cannot open the MuJoCo viewer (could not initialize GLFW)" in err
    assert "--viewer off" in err
