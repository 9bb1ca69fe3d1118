"""``handbridge hand calibrate`` and ``--hand-profile`` / ``--hand-length`` of ``track``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from handbridge.cli import main
from handbridge.hand.profile import HandProfile, load_profile, save_profile
from handbridge.render.source import SyntheticConfig, SyntheticSource
from handbridge.stereo import default_rig


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 rendered stereo pairs of a 0.195 m right hand waving, as image folders + rig."""
    root = tmp_path_factory.mktemp("clip")
    (root / "left").mkdir()
    (root / "right").mkdir()
    rig = default_rig()
    rig.save(root / "rig.yaml")
    cfg = SyntheticConfig(sequence="waving", frames=8, fps=30.0, hand_length=0.195, seed=23)
    with SyntheticSource(cfg, rig=rig) as src:
        for fr in src:
            cv2.imwrite(str(root / "left" / f"{fr.index:06d}.png"), fr.left)
            cv2.imwrite(str(root / "right" / f"{fr.index:06d}.png"), fr.right)
    return root


def _io(clip: Path) -> list[str]:
    return ["--left", str(clip / "left"), "--right", str(clip / "right"),
            "--calib", str(clip / "rig.yaml")]  # fmt: skip


def test_calibrate_then_track_with_the_profile(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "my_hand.yaml"
    assert main(["hand", "calibrate", *_io(clip), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    prof = load_profile(out)
    assert summary["hand_length_m"] == prof.hand_length and summary["frames"] == 8
    assert abs(prof.hand_length / 0.195 - 1.0) < 0.03
    assert prof.frames >= 1 and prof.side == "right"

    poses = tmp_path / "poses.npz"
    args = ["track", *_io(clip), "--fps", "30", "--out", str(poses), "--json"]
    assert main([*args, "--hand-profile", str(out)]) == 0
    tracked = json.loads(capsys.readouterr().out)
    assert tracked["hand_size"] == "profile"
    assert tracked["hand_length_m"] == pytest.approx(prof.hand_length)
    assert main([*args, "--hand-length", "0.2"]) == 0
    tracked = json.loads(capsys.readouterr().out)
    assert tracked["hand_size"] == "given" and tracked["hand_length_m"] == 0.2
    assert main(args) == 0  # neither: measured online from 0.18 m
    tracked = json.loads(capsys.readouterr().out)
    assert tracked["hand_size"] == "measured"
    assert abs(tracked["hand_length_m"] / 0.195 - 1.0) < 0.03


def test_hand_model_reads_a_profile(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = save_profile(HandProfile(hand_length=0.21, side="left"), tmp_path / "p.yaml")
    assert main(["hand", "model", "--hand-profile", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["hand_length_m"] == 0.21 and info["side"] == "left"


def test_bad_options_fail_before_any_work(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    poses = tmp_path / "poses.npz"
    track = ["track", *_io(clip), "--out", str(poses)]
    assert main([*track, "--hand-length", "0.5"]) == 1
    assert "--hand-length: hand_length must be a length in [0.1, 0.3] m, got 0.5" in (
        capsys.readouterr().err
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("hand_length: 0.18\nfinger_scales: {pinky: 1}\n", encoding="utf-8")
    assert main([*track, "--hand-profile", str(bad)]) == 1
    assert "unknown finger(s) ['pinky']" in capsys.readouterr().err
    assert main([*track, "--no-model-fit"]) == 1
    assert "--no-model-fit cannot measure the hand's size" in capsys.readouterr().err
    assert not poses.exists()
    with pytest.raises(SystemExit):  # argparse: the two are exclusive
        main([*track, "--hand-length", "0.2", "--hand-profile", str(bad)])
    capsys.readouterr()
    assert main(["hand", "calibrate", *_io(clip), "--out", str(tmp_path / "p.txt")]) == 1
    assert "valid suffixes: '.yaml', '.yml'" in capsys.readouterr().err
    missing = ["--left", str(tmp_path / "nope"), "--right", str(tmp_path / "nope2")]
    args = ["hand", "calibrate", *missing, "--calib", str(clip / "rig.yaml")]
    assert main([*args, "--out", str(tmp_path / "p.yaml")]) == 1
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "p.yaml").exists()
