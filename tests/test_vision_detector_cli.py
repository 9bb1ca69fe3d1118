"""``--detector`` on the CLI and in the loop config: valid names, a clear error for a
detector that is not installed, and the fallback of ``auto``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handbridge.cli import main
from handbridge.pipeline import LoopConfig
from handbridge.stereo import default_rig
from handbridge.vision.detector import UnknownDetector


def test_loop_config_names_the_valid_detectors() -> None:
    assert LoopConfig().detector == "none"  # old captures replay as recorded
    assert LoopConfig.from_record({"detector": "auto"}).detector == "auto"
    with pytest.raises(UnknownDetector, match="valid: 'auto', 'mediapipe', 'none'"):
        LoopConfig(detector="yolo")


def test_every_loop_command_takes_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("track", "teleop", "serve", "demo", "record", "eval"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        assert "--detector {auto,mediapipe,none}" in capsys.readouterr().out, cmd


def _folders(tmp: Path) -> tuple[Path, Path, Path]:
    import cv2

    rig = tmp / "rig.yaml"
    default_rig().save(rig)
    for side in ("left", "right"):
        (tmp / side).mkdir()
        cv2.imwrite(str(tmp / side / "000000.png"), np.zeros((480, 640, 3), np.uint8))
    return tmp / "left", tmp / "right", rig


def test_track_without_the_detector_installed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("HANDBRIDGE_CACHE", str(tmp_path / "empty-cache"))
    left, right, rig = _folders(tmp_path)
    args = ["track", "--left", str(left), "--right", str(right), "--calib", str(rig)]
    out = tmp_path / "p.npz"
    assert main([*args, "--out", str(out), "--detector", "mediapipe"]) == 1
    assert "python -m handbridge.vision.detector install" in capsys.readouterr().err
    assert not out.exists()
    # auto: the contour tracker alone, and the run succeeds
    assert main([*args, "--out", str(out), "--detector", "auto", "--json"]) == 0
    with np.load(out) as z:
        assert z["tips_source"].shape == (1, 5)
        assert set(z["tips_source"].ravel()) <= {"none", "predicted", "contour", "fit"}
