"""`handbridge retarget --hands 2`: a pair of robot hands from two hands' keypoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.cli import main
from handbridge.retarget.pair import MIRROR, facing_wrists


@pytest.fixture
def two_hands(tmp_path: Path, real_keypoints: np.ndarray) -> Path:
    kp = real_keypoints[::40]
    path = tmp_path / "two.npy"
    np.save(path, np.stack([kp @ MIRROR, kp], axis=1))
    return path


def test_pair_json_and_arrays(
    tmp_path: Path, two_hands: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_menagerie()
    n = len(np.load(two_hands))
    wrists = tmp_path / "w.npy"
    np.save(wrists, facing_wrists(0.3 * np.abs(np.linspace(-1, 1, n)), palms="each_other"))
    out = tmp_path / "pair.npz"
    argv = ["retarget", "--hands", "2", "--robot", "allegro", "--keypoints", str(two_hands)]
    code = main([*argv, "--wrists", str(wrists), "--out", str(out), "--json"])
    assert code == 0
    s = json.loads(capsys.readouterr().out)
    assert s["robots"] == ["allegro_left", "allegro_right"]
    assert s["pair"]["limit_violations"] == 0 and s["pair"]["penetration_frames"] == 0
    assert s["pair"]["backoff_frames"] > 0  # the hands were pressed together
    with np.load(out, allow_pickle=False) as data:
        assert data["left_q"].shape == (n, 16) and data["right_q"].shape == (n, 16)
        assert data["base_pose"].shape == (n, 2, 7)
        assert list(data["hand_sides"]) == ["left", "right"]
        assert data["between_penetration"].max() <= 1e-3


def test_pair_bad_input(
    tmp_path: Path, two_hands: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "o.npz")
    base = ["retarget", "--robot", "allegro", "--out", out]
    assert main([*base, "--hands", "3", "--keypoints", str(two_hands)]) == 1
    assert "--hands 3 is not supported; valid: 1, 2" in capsys.readouterr().err
    rights = tmp_path / "rr.npy"
    kp = np.load(two_hands)
    np.save(rights, np.stack([kp[:, 1], kp[:, 1]], axis=1))
    assert main([*base, "--hands", "2", "--keypoints", str(rights)]) == 1
    assert "both hands look like right hands" in capsys.readouterr().err
    assert main([*base, "--hands", "2", "--keypoints", str(two_hands), "--robot-left", "2f85"]) == 1
    assert "two hands of the same side; robots with both sides" in capsys.readouterr().err
    assert main([*base, "--wrists", str(two_hands), "--keypoints", str(two_hands)]) == 1
    assert "--wrists needs --hands 2" in capsys.readouterr().err
    assert not Path(out).exists()
