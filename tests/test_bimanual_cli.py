"""`--hands 2` on the loop commands: demo, record -> replay -> export, bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import FakeViewer, require_menagerie

from handbridge.cli import main
from handbridge.resources import data_path


def test_demo_two_hands_writes_a_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    require_menagerie()
    from handbridge.io.video import count_video_frames

    out = tmp_path / "pair.mp4"
    argv = ["demo", "--hands", "2", "--frames", "6", "--out", str(out), "--json"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["robots"] == ["allegro_left", "allegro_right"]
    assert result["max_penetration_mm"] <= 1.0
    assert min(result["hand_frames"].values()) >= 3 and result["hands_never_seen"] == []
    assert count_video_frames(out) == 6


def test_record_replay_export_two_hands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    require_menagerie()
    cap = tmp_path / "pair.mcap"
    argv = ["record", "--hands", "2", "--synthetic", "wave_and_pinch", "--frames", "5"]
    assert main([*argv, "--robot", "leap", "--out", str(cap)]) == 0
    capsys.readouterr()
    assert main(["replay", str(cap), "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert replay["exact"] and replay["compared"] == 5
    assert main(["replay", str(cap), "--commands-only", "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert replay["exact"] and replay["compared"] == 5 and "simulated states" in replay["what"]
    video = str(tmp_path / "v.mp4")
    assert main(["replay", str(cap), "--commands-only", "--video", video]) == 1
    assert "with --commands-only (or a capture without images) leave it out" in (
        capsys.readouterr().err
    )
    out = tmp_path / "pair.hdf5"
    assert main(["export", str(cap), "--out", str(out)]) == 0
    with h5py.File(out) as f:
        names = [n.decode() for n in f["robot/action_names"][()]]
        assert names[0] == "left/base_x" and any(n.startswith("right/") for n in names)


def test_two_hands_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "x.mcap")
    assert main(["record", "--hands", "3", "--synthetic", "handover", "--out", out]) == 1
    assert "--hands 3 is not supported; valid: 1, 2" in capsys.readouterr().err
    assert main(["record", "--hands", "2", "--synthetic", "waving", "--out", out]) == 1
    assert "unknown bimanual sequence 'waving'" in capsys.readouterr().err
    argv = ["record", "--hands", "2", "--robot", "robotiq_2f85", "--out", out]
    assert main(argv) == 1
    assert "robots with both sides" in capsys.readouterr().err
    assert not Path(out).exists()


def test_teleop_two_hands_viewer_shows_both_robots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    require_menagerie()
    import mujoco

    import handbridge.io.viewer as viewer_module
    from handbridge.io.capture import CaptureReader

    opened: list[FakeViewer] = []
    keys: list[object] = []

    def launch(model: mujoco.MjModel, data: mujoco.MjData, on_key: object = None) -> FakeViewer:
        keys.append(on_key)
        opened.append(FakeViewer(model, data, frames=5))
        return opened[-1]

    monkeypatch.setattr(viewer_module, "_launch_passive", launch)
    cap = tmp_path / "t.mcap"
    argv = ["teleop", "--hands", "2", "--fake-camera", "--viewer", "on", "--record", str(cap)]
    code = main([*argv, "--frames", "12", "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    (view,) = opened
    model = view.model
    bodies = [model.body(b).name for b in range(model.nbody)]  # type: ignore[attr-defined]
    # one scene with both robot hands, each with its fingers
    for prefix in ("left/", "right/"):
        assert sum(name.startswith(prefix) for name in bodies) >= 10, bodies
    # one sync per frame, each after the pair simulation stepped; the clutch key is wired
    assert len(view.times) == 5 and np.all(np.diff(view.times) > 0) and callable(keys[0])
    assert view.closed and "source ended: the viewer window was closed" in text
    # the frame that saw the closed window was still recorded
    counts = CaptureReader(cap).summary.counts
    assert counts["/robot/left/command"] == counts["/robot/right/command"] == 6


def test_teleop_two_hands_fake_camera_to_a_video(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_menagerie()
    from handbridge.io.video import count_video_frames

    video = tmp_path / "t.mp4"
    argv = ["teleop", "--hands", "2", "--fake-camera", "--viewer", "off", "--video", str(video)]
    assert main([*argv, "--quiet"]) == 0
    text = capsys.readouterr().out
    seen = re.search(r"hands seen: left (\d+), right (\d+)", text)
    assert seen is not None and min(int(seen[1]), int(seen[2])) >= 20, text
    frames = int(re.search(r"(\d+) frames", text)[1])  # type: ignore[index]
    # the stand-in cameras deliver the 45 rendered pairs, then "disconnect"
    assert frames == 45 and count_video_frames(video) == frames
    assert "source ended: the left camera 0 stopped delivering frames" in text


def test_teleop_two_hands_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    video = str(tmp_path / "t.mp4")
    base = ["teleop", "--viewer", "off", "--video", video]
    assert main([*base, "--hands", "3", "--fake-camera"]) == 1
    assert "--hands 3 is not supported; valid: 1, 2" in capsys.readouterr().err
    assert main([*base, "--hands", "2", "--fake-camera", "--synthetic", "crossing"]) == 1
    assert "give one input" in capsys.readouterr().err
    assert main([*base, "--hands", "2", "--fake-camera", "--frames", "0"]) == 1
    assert "--frames must be >= 1, got 0" in capsys.readouterr().err
    # two hands of one side: the right Allegro's config named for the left hand
    right = str(data_path("robots", "allegro_right.yaml"))
    assert main([*base, "--hands", "2", "--fake-camera", "--robot-left", right]) == 1
    err = capsys.readouterr().err
    assert "is 'allegro_right', a right robot: two hands of the same side" in err, err
    assert not Path(video).exists()


def test_replay_two_hands_commands_only_finds_a_different_simulation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    require_menagerie()
    from handbridge.io.capture_pair import resimulate_pair
    from handbridge.sim.pair import PairSimulation

    cap = tmp_path / "pair.mcap"
    argv = ["record", "--hands", "2", "--synthetic", "handover", "--frames", "3"]
    assert main([*argv, "--out", str(cap)]) == 0
    capsys.readouterr()
    assert resimulate_pair(cap).exact
    reset = PairSimulation.reset

    def nudged(self: PairSimulation, starts: object = None) -> object:
        state = reset(self, starts)  # type: ignore[arg-type]
        self.data.qpos[-1] += 1e-6  # a simulation that is not the recorded one
        return state

    monkeypatch.setattr(PairSimulation, "reset", nudged)
    again = resimulate_pair(cap)
    assert not again.exact and again.first_mismatch == 0 and again.max_abs_difference > 0
    assert main(["replay", str(cap), "--commands-only"]) == 1
    assert "0/3 frames reproduced bit-exactly; max |diff|" in capsys.readouterr().out
