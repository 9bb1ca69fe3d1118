"""``handbridge render``: files written, bad input refused without partial output."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import handbridge.render as render_pkg
from handbridge.cli import main
from handbridge.errors import GLBackendError
from handbridge.render import NPZ_KEYS, Scene, SceneConfig, StereoRenderer, load_groundtruth
from handbridge.stereo import default_rig


def test_public_api_names_exist() -> None:
    for name in render_pkg.__all__:
        assert hasattr(render_pkg, name), name


def test_render_writes_pngs_truth_and_meta(tmp_path: Path, capsys) -> None:
    out = tmp_path / "pinch"
    code = main(
        [
            "render",
            "--sequence",
            "pinch_grasp",
            "--object",
            "--frames",
            "3",
            "--background",
            "clutter",
            "--side",
            "left",
            "--hand-length",
            "0.16",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert sorted(p.name for p in (out / "left").iterdir()) == [f"{i:06d}.png" for i in range(3)]
    assert len(list((out / "right").iterdir())) == 3
    gt = load_groundtruth(out / "groundtruth.npz")
    for key in NPZ_KEYS:
        assert key in gt, key
    T = 3
    assert gt["keypoints_world"].shape == (T, 21, 3)
    assert gt["keypoints_left"].shape == (T, 21, 3)
    assert gt["joint_angles"].shape == (T, 20) and gt["joint_names"].shape == (20,)
    assert gt["wrist_pose"].shape == (T, 4, 4)
    assert gt["uv_left"].shape == (T, 21, 2) and gt["visible_right"].shape == (T, 21)
    assert gt["mask_left"].shape == (T, 480, 640) and gt["mask_left"].dtype == bool
    np.testing.assert_allclose(np.diff(gt["timestamps_left"]), 1 / 15.0)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["sequence"] == "pinch_grasp" and meta["config"]["side"] == "left"
    assert meta["object"]["kind"] == "ball"
    assert "mujoco" in meta["versions"] and meta["rig"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # staging gone
    assert "wrote 3 stereo frames" in capsys.readouterr().out


def test_render_video(tmp_path: Path) -> None:
    out = tmp_path / "vid"
    assert (
        main(
            [
                "render",
                "--sequence",
                "waving",
                "--frames",
                "4",
                "--video",
                "--no-masks",
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    import cv2

    cap = cv2.VideoCapture(str(out / "left.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert n == 4 and (out / "right.mp4").stat().st_size > 0
    assert "mask_left" not in load_groundtruth(out / "groundtruth.npz")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sequence", "juggling", "--frames", "2"], "unknown sequence 'juggling'.*'waving'"),
        (["--sequence", "waving", "--frames", "0"], "frames must be >= 1"),
        (["--sequence", "waving", "--frames", "-3"], "frames must be >= 1"),
        (
            ["--sequence", "waving", "--frames", "2", "--background", "jungle"],
            "unknown background 'jungle'.*'clutter'",
        ),
        (
            ["--sequence", "waving", "--frames", "2", "--side", "middle"],
            "unknown side 'middle'.*'left'",
        ),
        (["--sequence", "waving", "--frames", "2", "--object"], "no object variant"),
        (["--sequence", "waving", "--frames", "2", "--skin-tone", "green"], "unknown skin tone"),
    ],
)
def test_bad_input_is_an_error_and_writes_nothing(tmp_path: Path, capsys, args, message) -> None:
    out = tmp_path / "out"
    assert main(["render", *args, "--no-progress", "--out", str(out)]) == 1
    import re

    assert re.search(message, capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_unreadable_rig(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "rig.yaml"
    bad.write_text("%YAML:1.0\nnot: a rig\n")
    for rig in (bad, tmp_path / "missing.yaml"):
        code = main(
            [
                "render",
                "--sequence",
                "waving",
                "--frames",
                "2",
                "--rig",
                str(rig),
                "--no-progress",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        assert code == 1
        assert str(rig.name) in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_output_not_writable(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(
        [
            "render",
            "--sequence",
            "waving",
            "--frames",
            "2",
            "--no-progress",
            "--out",
            str(blocker / "sub"),
        ]
    )
    assert code == 1 and "not writable" in capsys.readouterr().err
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("x")
    assert (
        main(
            ["render", "--sequence", "waving", "--frames", "1", "--no-progress", "--out", str(full)]
        )
        == 1
    )
    assert "not empty" in capsys.readouterr().err
    assert [p.name for p in full.iterdir()] == ["keep.txt"]


def test_failure_mid_render_leaves_nothing(tmp_path: Path, monkeypatch) -> None:
    from handbridge.errors import RenderError
    from handbridge.render import source as source_mod

    calls = {"n": 0}
    real = source_mod.SyntheticSource.render_frame

    def failing(self, index):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RenderError("simulated failure")
        return real(self, index)

    monkeypatch.setattr(source_mod.SyntheticSource, "render_frame", failing)
    out = tmp_path / "out"
    assert (
        main(
            ["render", "--sequence", "waving", "--frames", "3", "--no-progress", "--out", str(out)]
        )
        == 1
    )
    assert list(tmp_path.iterdir()) == []


def test_no_gl_backend_is_a_clear_error(tmp_path: Path, monkeypatch, capsys) -> None:
    import handbridge.glbackend as gl

    def none_works() -> str:
        raise GLBackendError("no offscreen OpenGL backend works (tried MUJOCO_GL=egl, osmesa)")

    monkeypatch.setattr(gl, "select_gl_backend", none_works)
    assert (
        main(
            [
                "render",
                "--sequence",
                "waving",
                "--frames",
                "2",
                "--no-progress",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err
    assert "egl" in err and "osmesa" in err
    assert list(tmp_path.iterdir()) == []


def test_renderer_without_a_gl_context_raises(monkeypatch) -> None:
    import mujoco

    def broken(*args, **kwargs):
        raise mujoco.FatalError("gladLoadGL error")

    scene = Scene.build(default_rig(), None, SceneConfig())
    monkeypatch.setattr(mujoco, "GLContext", broken)
    with pytest.raises(GLBackendError, match=r"egl.*osmesa"):
        StereoRenderer(scene)
