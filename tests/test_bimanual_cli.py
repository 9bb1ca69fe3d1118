"""`--hands 2` on the loop commands: demo, record -> replay -> export, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import pytest
from conftest import require_menagerie

from handbridge.cli import main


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
