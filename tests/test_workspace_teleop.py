"""Teleoperation moves the robot hand: the tracked wrist drives the floating base."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.cli import main


def test_teleop_fake_camera_moves_the_hand(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    require_menagerie()
    from handbridge.io.capture import TOPIC_COMMAND, TOPIC_STATE, CaptureReader

    cap = tmp_path / "t.mcap"
    argv = ["teleop", "--fake-camera", "--frames", "14", "--viewer", "off", "--quiet"]
    argv += ["--video", str(tmp_path / "t.mp4"), "--record", str(cap), "--images", "none"]
    code = main(argv)
    text = capsys.readouterr().out
    assert code == 0, text
    reader = CaptureReader(cap)
    commands = [c for _, c in reader.decoded(TOPIC_COMMAND)]
    states = [s for _, s in reader.decoded(TOPIC_STATE)]
    assert len(commands) >= 10
    base = np.array([c.base_pose for c in commands])
    assert base.shape == (len(commands), 7)
    # The waving hand moves the root target (and the simulated root) by centimetres.
    assert np.ptp(base[:, :3], axis=0).max() > 0.01
    root = np.array([s.base_pose for s in states])
    assert np.ptp(root[:, :3], axis=0).max() > 0.01
    # The mapped wrist starts the hand above the table centre.
    assert np.linalg.norm(base[-1, :2]) < 0.15 and 0.45 < base[-1, 2] < 0.8
    # The dataset's actions are the wrist's 6 DoF, then the joint targets.
    import h5py

    from handbridge.io.export import BASE_ACTIONS, export_hdf5

    out = tmp_path / "d.hdf5"
    export_hdf5([cap], out)
    with h5py.File(out, "r") as h5:
        actions = h5["data/demo_0/actions"][()]
        names = [n.decode() for n in h5["robot/action_names"][()]]
    assert names[:6] == list(BASE_ACTIONS) and names[6:] == list(commands[0].joint_names)
    np.testing.assert_allclose(actions[:, :3], base[:, :3])
    np.testing.assert_allclose(actions[:, 6:], np.array([c.q for c in commands]))
    angle = np.linalg.norm(actions[:, 3:6], axis=1)
    np.testing.assert_allclose(np.cos(angle / 2), np.abs(base[:, 3]), atol=1e-9)


def test_teleop_with_a_fixed_base_keeps_it_still(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    require_menagerie()
    from handbridge.io.capture import TOPIC_COMMAND, CaptureReader

    cap = tmp_path / "f.mcap"
    argv = ["teleop", "--fake-camera", "--frames", "4", "--viewer", "off", "--quiet"]
    argv += ["--video", str(tmp_path / "f.mp4"), "--record", str(cap), "--base", "fixed"]
    assert main([*argv, "--images", "none"]) == 0, capsys.readouterr().out
    commands = [c for _, c in CaptureReader(cap).decoded(TOPIC_COMMAND)]
    assert commands and all(c.base_pose.size == 0 for c in commands)


def test_bad_clutch_option_is_a_clear_error(capsys: pytest.CaptureFixture[str]):
    require_menagerie()
    code = main(["teleop", "--fake-camera", "--clutch", "2", "--viewer", "off", "--quiet"])
    assert code != 0
    assert "--clutch '2' must be START:END in seconds" in capsys.readouterr().err


def test_demo_pick_and_lift_reports_the_pick(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    require_menagerie()
    import json

    argv = ["demo", "--sequence", "pick_and_lift", "--object", "mug", "--robot", "allegro"]
    code = main([*argv, "--seed", "4", "--frames", "12", "--no-video", "--json", "--quiet"])
    out = capsys.readouterr().out
    assert code == 0, out
    summary = json.loads(out)
    for key in ("lifted", "object_lift_m", "grasp_epsilon_median", "wrist_error_mm"):
        assert key in summary
    assert summary["lifted"] is False  # 12 frames: still reaching
    assert summary["frames"] == 12 and summary["object"] == "mug"
    # Out of contact, the root follows the mapped tracked wrist closely.
    assert summary["wrist_error_mm"] < 5.0 and summary["wrist_error_deg"] < 3.0
    assert summary["max_penetration_mm"]["object_scene"] < 1.0


def test_demo_pick_bad_requests(capsys: pytest.CaptureFixture[str]):
    assert main(["demo", "--sequence", "pick_and_lift", "--no-video", "--quiet"]) != 0
    assert "--sequence pick_and_lift needs --object" in capsys.readouterr().err
    assert main(["demo", "--object", "cube", "--no-video", "--quiet"]) != 0
    assert "--object goes with --sequence pick_and_lift, not 'waving'" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse lists the objects
        main(["demo", "--sequence", "pick_and_lift", "--object", "bottle"])
    assert "invalid choice: 'bottle' (choose from 'cube', 'cylinder'" in capsys.readouterr().err
