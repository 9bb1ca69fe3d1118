"""Bad input, table-driven: every command, every file kind, the bridge both ways.

Each CLI case runs ``handbridge.cli.main`` in-process and asserts a non-zero exit with one
error line on stderr naming the bad value (never a traceback, never an "internal error"),
or, for a case marked handled, exit 0 with the problem flagged. The bridge cases feed
hostile frames to the decoder (receiving side) and hostile values to the encoder and
publisher (sending side).
"""

from __future__ import annotations

import contextlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import SHARED

from handbridge.cli import EXIT_INTERNAL, main
from handbridge.errors import BridgeError, HandbridgeError
from handbridge.io.bridge import Dropped, MessageLimits, decode_message, encode_message
from handbridge.retarget.command import RobotCommand

REPO = Path(__file__).resolve().parent.parent
RIG = REPO / "handbridge" / "data" / "calib" / "default.yaml"


def _rig_text(**replace: str) -> str:
    text = RIG.read_text()
    for old, new in replace.items():
        text = re.sub(old, new, text, count=1)
    return text


@pytest.fixture(scope="module")
def d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of bad (and a few good) input files, made once for the module."""
    root = tmp_path_factory.mktemp("bad")
    real = np.load(SHARED / "data" / "human_hand_keypoints_right.npy")[:12]
    np.save(root / "good.npy", real)
    np.save(root / "mm.npy", real * 1e3)
    np.save(root / "cm.npy", real * 1e2)
    np.save(root / "mega.npy", real * 1e6)
    np.save(root / "zeros.npy", np.zeros((4, 21, 3)))
    line = np.zeros((3, 21, 3))
    line[..., 0] = np.linspace(0, 0.18, 21)
    np.save(root / "collinear.npy", line)
    np.save(root / "complex.npy", real.astype(complex))
    np.save(root / "empty.npy", np.zeros((0, 21, 3)))
    np.save(root / "nan.npy", np.full((5, 21, 3), np.nan))
    np.save(root / "inf.npy", np.full((2, 21, 3), np.inf))
    np.save(root / "shape.npy", np.zeros((3, 20, 3)))
    np.save(root / "flat.npy", np.zeros(63))
    np.save(root / "strings.npy", np.array(["a", "b"]))
    structured = np.zeros(3, dtype=[("x", float), ("y", float)])
    np.save(root / "structured.npy", structured)
    np.save(root / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    np.save(root / "left.npy", real * np.array([-1.0, 1.0, 1.0]))  # the mirror: a left hand
    np.savez(root / "kp_other_keys.npz", a=real, b=real)
    np.savez(root / "kp.npz", keypoints=real)
    with (root / "npy_named.npz").open("wb") as f:  # np.save would add .npy
        np.save(f, real)
    (root / "adir.npz").mkdir()
    (root / "text.npy").write_text("this is not numpy")
    (root / "folder.npy").mkdir()
    np.save(root / "angles.npy", np.zeros((3, 20)))
    np.savez(root / "poses_nokey.npz", q=np.zeros((3, 20)))
    np.savez(root / "poses_shape.npz", joint_angles=np.zeros((3, 19)))
    np.savez(root / "poses_nan.npz", joint_angles=np.full((3, 20), np.nan))
    np.savez(root / "poses_complex.npz", joint_angles=np.zeros((3, 20), complex))
    np.savez(root / "poses_empty.npz", joint_angles=np.zeros((0, 20)))
    (root / "file").write_text("a file where a folder is wanted")
    from handbridge.hand import HandModel

    model = HandModel.default()
    track_like = np.stack([model.random_angles(np.random.default_rng(1), 1)[0] for _ in range(4)])
    track_like[2] = np.nan  # a frame without a hand, as `track` writes it
    np.savez(root / "poses_from_track.npz", joint_angles=track_like,
             joint_names=np.array(["x"] * 20), has_hand=np.array([1, 1, 0, 1], bool))  # fmt: skip
    rigs = {
        "rig_T_huge.yaml": _rig_text(**{r"-0\.12, 0\., 0\.": "-1e300, 0., 0."}),
        "rig_T_km.yaml": _rig_text(**{r"-0\.12, 0\., 0\.": "-120., 0., 0."}),
        "rig_T_zero.yaml": _rig_text(**{r"-0\.12, 0\., 0\.": "0., 0., 0."}),
        "rig_T_nan.yaml": _rig_text(**{r"-0\.12, 0\., 0\.": ".nan, 0., 0."}),
        "rig_f_tiny.yaml": _rig_text(**{r"415\.69219381653056, 0\., 319\.5": "0.001, 0., 319.5"}),
        "rig_f_huge.yaml": _rig_text(**{r"415\.69219381653056, 0\., 319\.5": "1e9, 0., 319.5"}),
        "rig_f_neg.yaml": _rig_text(**{r"415\.69219381653056, 0\., 319\.5": "-415., 0., 319.5"}),
        "rig_width.yaml": _rig_text(**{r"image_width: 640": "image_width: 10000000"}),
        "rig_width0.yaml": _rig_text(**{r"image_width: 640": "image_width: 0"}),
        "rig_cx.yaml": _rig_text(**{r"0\., 319\.5": "0., 1e7"}),
        "rig_R.yaml": _rig_text(**{r"1\., 0\., 0\., 0\., 1\.": "2., 0., 0., 0., 1."}),
        "rig_noT.yaml": re.sub(r"T: !!opencv-matrix\n(   .*\n)+", "", RIG.read_text(), count=1),
        "rig_garbage.yaml": "%YAML 1.2\n---\n[[[ not a rig",
        "rig_empty.yaml": "",
    }  # fmt: skip
    for name, text in rigs.items():
        (root / name).write_text(text)
    (root / "rig.txt").write_text(RIG.read_text())
    gray = root / "gray"
    for side in ("left", "right"):
        (gray / side).mkdir(parents=True)
        import cv2

        ramp = np.tile(np.arange(640, dtype=np.uint8)[None] // 3, (480, 1))  # a grey picture
        cv2.imwrite(str(gray / side / "000000.png"), ramp)
        (root / "empty_dir" / side).mkdir(parents=True)
    (root / "not.mcap").write_bytes(b"not an mcap file at all")
    from handbridge.io.capture import CaptureWriter

    with CaptureWriter(root / "badrig.mcap", {"rig": "[1, 2, 3]", "loop": "{}"}):
        pass
    with CaptureWriter(root / "norig.mcap", {"robot": "allegro"}):
        pass
    return root


# (id, argv with {d} for the folder, a substring the one error line must hold)
CASES: list[tuple[str, str, str]] = [
    # --- hand ik: keypoint files
    ("ik-mm", "hand ik --keypoints {d}/mm.npy --out {d}/o.npz", "look like millimetres"),
    ("ik-cm", "hand ik --keypoints {d}/cm.npy --out {d}/o.npz", "look like centimetres"),
    ("ik-x1e6", "hand ik --keypoints {d}/mega.npy --out {d}/o.npz", "look like micrometres"),
    ("ik-zeros", "hand ik --keypoints {d}/zeros.npy --out {d}/o.npz", "degenerate"),
    ("ik-collinear", "hand ik --keypoints {d}/collinear.npy --out {d}/o.npz", "degenerate"),
    ("ik-complex", "hand ik --keypoints {d}/complex.npy --out {d}/o.npz", "complex"),
    ("ik-empty", "hand ik --keypoints {d}/empty.npy --out {d}/o.npz", "is empty"),
    ("ik-nan", "hand ik --keypoints {d}/nan.npy --out {d}/o.npz", "no frame has finite"),
    ("ik-inf", "hand ik --keypoints {d}/inf.npy --out {d}/o.npz", "no frame has finite"),
    ("ik-shape", "hand ik --keypoints {d}/shape.npy --out {d}/o.npz", "(3, 20, 3)"),
    ("ik-flat", "hand ik --keypoints {d}/flat.npy --out {d}/o.npz", "(63,)"),
    ("ik-strings", "hand ik --keypoints {d}/strings.npy --out {d}/o.npz", "dtype <U1"),
    ("ik-structured", "hand ik --keypoints {d}/structured.npy --out {d}/o.npz", "structured"),
    ("ik-objects", "hand ik --keypoints {d}/objects.npy --out {d}/o.npz", "pickle"),
    ("ik-npz-keys", "hand ik --keypoints {d}/kp_other_keys.npz --out {d}/o.npz", "'a', 'b'"),
    ("ik-npy-as-npz", "hand ik --keypoints {d}/npy_named.npz --out {d}/o.npz", "named .npz"),
    ("ik-text", "hand ik --keypoints {d}/text.npy --out {d}/o.npz", "not a NumPy"),
    ("ik-folder", "hand ik --keypoints {d}/folder.npy --out {d}/o.npz", "is not a file"),
    ("ik-missing", "hand ik --keypoints {d}/missing.npy --out {d}/o.npz", "does not exist"),
    ("ik-hand-1e9", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --hand-length 1e9",
     "1000000000"),
    ("ik-hand-nan", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --hand-length nan", "nan"),
    ("ik-hand-neg", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --hand-length -0.2", "-0.2"),
    ("ik-coupling", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --coupling 2", "coupling"),
    ("ik-coupling-nan", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --coupling nan", "nan"),
    ("ik-out-under-file", "hand ik --keypoints {d}/good.npy --out {d}/file/o.npz", "is a file"),
    ("ik-out-folder", "hand ik --keypoints {d}/good.npy --out {d}/adir.npz", "is a folder"),
    ("ik-out-empty", "hand ik --keypoints {d}/good.npy --out ''", "not a file name"),
    ("ik-config-missing", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --config {d}/no.yaml",
     "no.yaml"),
    ("model-hand-1e9", "hand model --hand-length 1e9", "1000000000"),
    ("model-config-garbage", "hand model --config {d}/rig_garbage.yaml", "rig_garbage.yaml"),
    # --- retarget
    ("rt-mm", "retarget --robot allegro --keypoints {d}/mm.npy --out {d}/q.npz",
     "look like millimetres"),
    ("rt-empty", "retarget --robot allegro --keypoints {d}/empty.npy --out {d}/q.npz", "is empty"),
    ("rt-nan", "retarget --robot allegro --keypoints {d}/nan.npy --out {d}/q.npz",
     "no frame has finite"),
    ("rt-zeros", "retarget --robot allegro --keypoints {d}/zeros.npy --out {d}/q.npz",
     "degenerate"),
    ("rt-complex", "retarget --robot allegro --keypoints {d}/complex.npy --out {d}/q.npz",
     "complex"),
    ("rt-structured", "retarget --robot allegro --keypoints {d}/structured.npy --out {d}/q.npz",
     "structured"),
    ("rt-npz-keys", "retarget --robot allegro --keypoints {d}/kp_other_keys.npz --out {d}/q.npz",
     "want one of 'keypoints'"),
    ("rt-poses-npy-as-npz", "retarget --robot allegro --poses {d}/npy_named.npz --out {d}/q.npz",
     "named .npz"),
    ("rt-poses-nokey", "retarget --robot allegro --poses {d}/poses_nokey.npz --out {d}/q.npz",
     "'joint_angles', 'angles'"),
    ("rt-poses-shape", "retarget --robot allegro --poses {d}/poses_shape.npz --out {d}/q.npz",
     "(3, 19)"),
    ("rt-poses-nan", "retarget --robot allegro --poses {d}/poses_nan.npz --out {d}/q.npz",
     "no frame has finite"),
    ("rt-poses-complex", "retarget --robot allegro --poses {d}/poses_complex.npz --out {d}/q.npz",
     "complex"),
    ("rt-poses-empty", "retarget --robot allegro --poses {d}/poses_empty.npz --out {d}/q.npz",
     "is empty"),
    ("rt-robot", "retarget --robot r2d2 --keypoints {d}/good.npy --out {d}/q.npz", "'r2d2'"),
    ("rt-out-under-file", "retarget --robot allegro --keypoints {d}/good.npy --out {d}/file/q.npz",
     "is a file"),
    ("rt-render-under-file", "retarget --robot allegro --keypoints {d}/good.npy --out {d}/q2.npz "
     "--render {d}/file/x.mp4", "is a file"),
    ("rt-render-suffix", "retarget --robot allegro --keypoints {d}/good.npy --out {d}/q2.npz "
     "--render {d}/x.gif", "'.gif'"),
    ("rt-config-missing", "retarget --robot allegro --config {d}/none.yaml --keypoints "
     "{d}/good.npy --out {d}/q.npz", "none.yaml"),
    # --- calib
    ("calib-out-under-file", "calib calibrate --pairs {shared}/data/stereo_chessboard --board 9x6 "
     "--out {d}/file/r.yaml", "is a file"),
    ("calib-out-suffix", "calib calibrate --pairs {shared}/data/stereo_chessboard --out {d}/r.txt",
     "'.txt'"),
    ("calib-out-folder", "calib calibrate --pairs {shared}/data/stereo_chessboard --out "
     "{d}/folder.npy", "suffix"),
    ("calib-board", "calib calibrate --pairs {shared}/data/stereo_chessboard --board 0x6 --out "
     "{d}/r.yaml", "0x6"),
    ("calib-board-text", "calib calibrate --pairs {shared}/data/stereo_chessboard --board nine "
     "--out {d}/r.yaml", "nine"),
    ("calib-square", "calib calibrate --pairs {shared}/data/stereo_chessboard --square -1 --out "
     "{d}/r.yaml", "-1"),
    ("calib-square-nan", "calib calibrate --pairs {shared}/data/stereo_chessboard --square nan "
     "--out {d}/r.yaml", "nan"),
    ("calib-pairs-missing", "calib calibrate --pairs {d}/nowhere --out {d}/r.yaml", "nowhere"),
    ("calib-pairs-empty", "calib calibrate --pairs {d}/folder.npy --out {d}/r.yaml",
     "folder.npy"),
    ("show-T-huge", "calib show {d}/rig_T_huge.yaml", "baseline"),
    ("show-T-km", "calib show {d}/rig_T_km.yaml", "baseline |T| = 120 m"),
    ("show-T-zero", "calib show {d}/rig_T_zero.yaml", "zero baseline"),
    ("show-T-nan", "calib show {d}/rig_T_nan.yaml", "nan"),
    ("show-f-tiny", "calib show {d}/rig_f_tiny.yaml", "fx = 0.001"),
    ("show-f-huge", "calib show {d}/rig_f_huge.yaml", "fx = 1e+09"),
    ("show-f-neg", "calib show {d}/rig_f_neg.yaml", "-415"),
    ("show-width", "calib show {d}/rig_width.yaml", "10000000"),
    ("show-width0", "calib show {d}/rig_width0.yaml", "0"),
    ("show-cx", "calib show {d}/rig_cx.yaml", "cx = 1e+07"),
    ("show-R", "calib show {d}/rig_R.yaml", "rotation"),
    ("show-noT", "calib show {d}/rig_noT.yaml", "T"),
    ("show-garbage", "calib show {d}/rig_garbage.yaml", "rig_garbage.yaml"),
    ("show-empty", "calib show {d}/rig_empty.yaml", "rig_empty.yaml"),
    ("show-missing", "calib show {d}/none.yaml", "none.yaml"),
    # --- track
    ("track-gray", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} --out "
     "{d}/p.npz", "grayscale"),
    ("track-not-video", "track --left {d}/text.npy --right {d}/text.npy --calib {rig} --out "
     "{d}/p.npz", "text.npy"),
    ("track-empty-dirs", "track --left {d}/empty_dir/left --right {d}/empty_dir/right --calib "
     "{rig} --out {d}/p.npz", "empty_dir"),
    ("track-bad-rig", "track --left {d}/gray/left --right {d}/gray/right --calib "
     "{d}/rig_T_huge.yaml --out {d}/p.npz", "baseline"),
    ("track-out-under-file", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} "
     "--out {d}/file/p.npz", "is a file"),
    ("track-hand-length", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} "
     "--out {d}/p.npz --hand-length 5", "5"),
    ("track-fps", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} --out "
     "{d}/p.npz --fps nan", "nan"),
    ("track-skin", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} --out "
     "{d}/p.npz --skin {d}/text.npy", "text.npy"),
    # --- render
    ("render-frames-1e9", "render --sequence waving --frames 1000000000 --out {d}/r1",
     "1000000000"),
    ("render-frames-0", "render --sequence waving --frames 0 --out {d}/r1", "frames must be >= 1"),
    ("render-sequence", "render --sequence moonwalk --frames 2 --out {d}/r1", "'moonwalk'"),
    ("render-hand", "render --sequence waving --frames 2 --hand-length 1.8 --out {d}/r1", "1.8"),
    ("render-fps", "render --sequence waving --frames 2 --fps 0 --out {d}/r1", "fps"),
    ("render-noise", "render --sequence waving --frames 2 --noise -3 --out {d}/r1", "-3"),
    ("render-drop", "render --sequence waving --frames 2 --drop-rate 1.5 --out {d}/r1", "1.5"),
    ("render-rig", "render --sequence waving --frames 2 --rig {d}/rig_T_huge.yaml --out {d}/r1",
     "baseline"),
    ("render-out-file", "render --sequence waving --frames 2 --out {d}/file", "is a file"),
    ("render-out-under-file", "render --sequence waving --frames 2 --out {d}/file/r", "is a file"),
    # --- record / replay / export
    ("record-out-under-file", "record --synthetic waving --frames 2 --out {d}/file/c.mcap",
     "is a file"),
    ("record-out-suffix", "record --synthetic waving --frames 2 --out {d}/c.txt", "'.txt'"),
    ("record-frames", "record --synthetic waving --frames -2 --out {d}/c.mcap", "-2"),
    ("record-two-inputs", "record --synthetic waving --fake-camera --out {d}/c.mcap",
     "exactly one input"),
    ("replay-bad-rig", "replay {d}/badrig.mcap", "rig record is a list, not a mapping"),
    ("replay-no-rig", "replay {d}/norig.mcap", "does not say how it was made"),
    ("replay-not-mcap", "replay {d}/not.mcap", "not.mcap"),
    ("replay-missing", "replay {d}/none.mcap", "none.mcap"),
    ("replay-video-under-file", "replay {d}/badrig.mcap --video {d}/file/v.mp4", "is a file"),
    ("export-not-mcap", "export {d}/not.mcap --out {d}/x.hdf5", "not.mcap"),
    ("export-out-under-file", "export {d}/badrig.mcap --out {d}/file/x.hdf5", "is a file"),
    ("export-out-suffix", "export {d}/badrig.mcap --out {d}/x.csv", "'.csv'"),
    # --- serve / sim / demo / teleop
    ("serve-exposed", "serve --synthetic waving --bind tcp://0.0.0.0:5999", "without auth"),
    ("serve-transport", "serve --synthetic waving --bind udp://127.0.0.1:5999", "'udp'"),
    ("serve-keys", "serve --synthetic waving --keys {d}/nowhere", "nowhere"),
    ("serve-bind-and-port", "serve --synthetic waving --bind tcp://127.0.0.1:1 --port 2",
     "not both"),
    ("sim-idle-nan", "sim --connect tcp://127.0.0.1:5999 --idle nan", "--idle"),
    ("sim-idle-neg", "sim --connect tcp://127.0.0.1:5999 --idle -5", "-5"),
    ("sim-wait-neg", "sim --connect tcp://127.0.0.1:5999 --wait -1", "--wait"),
    ("sim-transport", "sim --connect udp://1.2.3.4:5", "'udp'"),
    ("sim-exposed", "sim --connect tcp://10.0.0.9:5556", "without auth"),
    ("sim-frames", "sim --connect tcp://127.0.0.1:5999 --frames 0", "0"),
    ("sim-video", "sim --connect tcp://127.0.0.1:5999 --video {d}/file/v.mp4", "is a file"),
    ("demo-out-under-file", "demo --frames 2 --out {d}/file/demo.mp4", "is a file"),
    ("demo-out-suffix", "demo --frames 2 --out {d}/demo.txt", "'.txt'"),
    ("demo-panel", "demo --frames 2 --panel big --no-video", "'big'"),
    ("teleop-record-under-file", "teleop --fake-camera --record {d}/file/t.mcap", "is a file"),
]  # fmt: skip

# Handled and flagged: exit 0, the problem said on stderr (and in the JSON).
HANDLED: list[tuple[str, str, str]] = [
    ("ik-right-as-left", "hand ik --keypoints {d}/good.npy --out {d}/h.npz --side left --json",
     "look like a right hand"),
    ("ik-left-as-right", "hand ik --keypoints {d}/left.npy --out {d}/h.npz --json",
     "look like a left hand"),
    ("ik-npz-keypoints", "hand ik --keypoints {d}/kp.npz --out {d}/h.npz --json", ""),
    ("track-to-retarget", "retarget --robot allegro --poses {d}/poses_from_track.npz --out "
     "{d}/h.npz --json", ""),
]  # fmt: skip


def _argv(template: str, d: Path) -> list[str]:
    import shlex

    text = template.format(d=d, shared=SHARED, rig=RIG)
    return shlex.split(text)


@pytest.mark.parametrize(("argv", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_cli_input_is_one_line_and_nonzero(
    argv: str, needle: str, d: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main(_argv(argv, d))
    except SystemExit as exc:  # argparse: usage error, exit 2
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert code not in (0, EXIT_INTERNAL), (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
    lines = [
        line
        for line in err.splitlines()
        if line.strip() and not line.startswith(("warning:", "WARNING ")) and "%|" not in line
    ]
    assert len(lines) == 1 or code == 2, err
    assert needle in err, (needle, err)


@pytest.mark.parametrize(("argv", "needle"), [c[1:] for c in HANDLED], ids=[c[0] for c in HANDLED])
def test_handled_input_is_flagged(
    argv: str, needle: str, d: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_argv(argv, d)) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert needle in captured.err
    assert summary["side_mismatch"] == bool(needle)
    if "poses_from_track" in argv:  # the documented track -> retarget --poses workflow
        assert summary["frames"] == 4 and summary["unusable_frames"] == 1
        assert summary["flags"]["held"] >= 1


def test_nothing_is_left_behind_by_a_failed_command(d: Path) -> None:
    before = sorted(p.name for p in d.iterdir())
    for case in CASES[:30]:
        with contextlib.suppress(SystemExit):
            main(_argv(case[1], d))
    assert sorted(p.name for p in d.iterdir()) == before


def test_hand_ik_out_without_suffix_prints_the_real_name(
    d: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["hand", "ik", "--keypoints", str(d / "good.npy"), "--out", str(d / "nosuf")]) == 0
    assert f"wrote {d / 'nosuf.npz'}" in capsys.readouterr().out
    assert (d / "nosuf.npz").is_file() and not (d / "nosuf").exists()
    (d / "nosuf.npz").unlink()


def test_all_nan_json_is_strict(d: Path, capsys: pytest.CaptureFixture[str]) -> None:
    keypoints = np.load(d / "good.npy")
    keypoints[1:] = np.nan  # one frame: residual percentiles over one value; NaN rows
    np.save(d / "one.npy", keypoints)
    assert main(["hand", "ik", "--keypoints", str(d / "one.npy"), "--out", str(d / "one.npz"),
                 "--json"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in JSON output"))
    (d / "one.npz").unlink()
    (d / "one.npy").unlink()


# --------------------------------------------------------------------------- bridge

_GOOD = RobotCommand("t", ("a", "b"), np.zeros(2), np.zeros(1), 0.0, True, index=1).to_record()
_ENV = json.loads(encode_message("command", _GOOD, 0.0, 1)[1])


def _env(**changes: Any) -> bytes:
    return json.dumps(dict(_ENV, **changes)).encode()


def _body(**changes: Any) -> bytes:
    return _env(body=dict(_GOOD, **changes))


RECEIVED: list[tuple[str, list[bytes], str]] = [
    ("deep", [b"hb.command", b"[" * 5000 + b"]" * 5000], "depth"),
    ("deep-in-body", [b"hb.command", _body(robot=[[[[[[[[[[[[[[[[["x"]]]]]]]]]]]]]]]]])], "depth"),
    ("1e999", [b"hb.command", _body(index=1).replace(b'"index": 1', b'"index": 1e999')], "number"),
    ("-1e999", [b"hb.command", _env().replace(b'"t": 0.0', b'"t": -1e999')], "number"),
    ("NaN", [b"hb.command", _env().replace(b'"t": 0.0', b'"t": NaN')], "number"),
    ("big-int", [b"hb.command", _env().replace(b'"seq": 1', b'"seq": ' + b"9" * 40)], "number"),
    ("shape-2**70", [b"hb.command", _body(q={"dtype": "float64", "shape": [2**70], "b64": ""})],
     "number"),
    ("shape-2**30^2", [b"hb.command", _body(q={"dtype": "float64", "shape": [2**30, 2**30],
                                               "b64": ""})], "body"),
    ("shape-negative", [b"hb.command", _body(q={"dtype": "float64", "shape": [-1], "b64": ""})],
     "body"),
    ("names-lists", [b"hb.command", _body(joint_names=[["a"], ["b"]])], "body"),
    ("names-repeat", [b"hb.command", _body(joint_names=["a", "a"])], "body"),
    ("names-count", [b"hb.command", _body(joint_names=["a"])], "body"),
    ("q-dtype", [b"hb.command", _body(q={"dtype": "complex128", "shape": [2], "b64": ""})],
     "body"),
    ("q-b64", [b"hb.command", _body(q={"dtype": "float64", "shape": [2], "b64": "!!"})], "body"),
    ("q-missing", [b"hb.command", _env(body={k: v for k, v in _GOOD.items() if k != "q"})],
     "body"),
    ("flag-unknown", [b"hb.command", _body(flags=["launch"])], "body"),
    ("index-float", [b"hb.command", _body(index=1.5)], "body"),
    ("index-huge", [b"hb.command", _body(index=2**53)], "body"),
    ("success-str", [b"hb.command", _body(success="true")], "body"),
    ("body-list", [b"hb.command", _env(body=[1, 2])], "envelope"),
    ("seq-negative", [b"hb.command", _env(seq=-1)], "envelope"),
    ("seq-bool", [b"hb.command", _env(seq=True)], "envelope"),
    ("t-string", [b"hb.command", _env(t="now")], "envelope"),
    ("extra-key", [b"hb.command", _env(extra=1)], "envelope"),
    ("version", [b"hb.command", _env(v=99)], "version"),
    ("kind-mismatch", [b"hb.command", _env(kind="pose")], "kind"),
    ("topic", [b"hb.launch", _env()], "topic"),
    ("topic-binary", [b"\xff\xfe", _env()], "topic"),
    ("one-frame", [b"hb.command"], "frames"),
    ("three-frames", [b"hb.command", _env(), b"x"], "frames"),
    ("not-utf8", [b"hb.command", b"\xff" + _env()], "json"),
    ("not-json", [b"hb.command", b"{oops"], "json"),
    ("json-string", [b"hb.command", b'"just a string"'], "envelope"),
    ("oversize", [b"hb.command", b" " * 70_000 + _env()], "oversize"),
    ("heartbeat-body", [b"hb.heartbeat", json.dumps(dict(_ENV, kind="heartbeat")).encode()],
     "body"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("frames", "reason"), [c[1:] for c in RECEIVED], ids=[c[0] for c in RECEIVED]
)
def test_bridge_receiving_side_drops_and_names_the_reason(frames: list[bytes], reason: str) -> None:
    out = decode_message(
        frames,
        {"command": RobotCommand.from_record, "heartbeat": None},
        MessageLimits(max_bytes=65_536),
        0.0,
    )
    assert isinstance(out, Dropped), out
    assert out.reason == reason, out


SENT: list[tuple[str, Any, str]] = [
    ("nan-body", {"x": float("nan")}, "strict JSON"),
    ("inf-t", None, "strict JSON"),
    ("unknown-kind", "kind", "unknown"),
    ("object-body", {"x": object()}, "strict JSON"),
]


@pytest.mark.parametrize(("body", "needle"), [c[1:] for c in SENT], ids=[c[0] for c in SENT])
def test_bridge_sending_side_refuses_what_is_not_strict_json(body: Any, needle: str) -> None:
    with pytest.raises(BridgeError, match=needle):
        if body is None:
            encode_message("command", {}, float("inf"), 1)
        elif body == "kind":
            encode_message("launch", {}, 0.0, 1)
        else:
            encode_message("command", body, 0.0, 1)


def test_publisher_refuses_a_value_that_is_not_a_record() -> None:
    from handbridge.io.bridge import Publisher

    with Publisher("tcp://127.0.0.1:0") as pub, pytest.raises(HandbridgeError, match="int"):
        pub.publish("command", 5, 0.0, 1)


def test_case_count() -> None:
    assert len(CASES) + len(HANDLED) + len(RECEIVED) + len(SENT) + len(API) >= 80


# --------------------------------------------------------------------------- Python API


def _gray_bgr() -> np.ndarray:
    ramp = np.tile((np.arange(640) // 3).astype(np.uint8)[None], (480, 1))
    return np.repeat(ramp[..., None], 3, axis=2)


def _api_cases() -> list[tuple[str, Any, type[Exception], str]]:
    from handbridge.errors import CalibrationError, HandModelError, VisionError
    from handbridge.hand.model import HandModel
    from handbridge.stereo import StereoRig, default_rig
    from handbridge.stereo.camera import CameraIntrinsics
    from handbridge.vision.tracker import check_image

    cam = default_rig().left
    model = HandModel.default()
    return [
        ("coupling-4", lambda: HandModel.default(coupling=[0.5] * 4), HandModelError, "five"),
        ("coupling-text", lambda: HandModel.default(coupling="x"), HandModelError, "coupling"),
        ("hand-1e9", lambda: HandModel.default(hand_length=1e9), HandModelError, "1000000000"),
        ("forward-array", lambda: model.forward(np.zeros(20)), HandModelError, "HandPose"),
        ("forward-none", lambda: model.forward(None), HandModelError, "NoneType"),
        ("gray-bgr", lambda: check_image(_gray_bgr(), (640, 480), "left"), VisionError,
         "grayscale"),
        ("gray-2d", lambda: check_image(_gray_bgr()[..., 0], (640, 480), "left"), VisionError,
         "grayscale"),
        ("baseline-1e300", lambda: StereoRig(cam, cam, np.eye(3), [-1e300, 0, 0]),
         CalibrationError, "baseline"),
        ("focal-1e-3", lambda: CameraIntrinsics(np.diag([1e-3, 1e-3, 1.0]), np.zeros(5), 640,
                                                480), CalibrationError, "fx = 0.001"),
        ("size-1e6", lambda: CameraIntrinsics(cam.K, np.zeros(5), 10**6, 480),
         CalibrationError, "1000000"),
        ("rig-record-list", lambda: StereoRig.from_record([1]), CalibrationError, "list"),
        ("rig-record-keys", lambda: StereoRig.from_record({"left": {}}), CalibrationError,
         "lacks"),
    ]  # fmt: skip


API = _api_cases()


@pytest.mark.parametrize(("call", "error", "needle"), [c[1:] for c in API], ids=[c[0] for c in API])
def test_python_api_raises_our_errors(call: Any, error: type[Exception], needle: str) -> None:
    with pytest.raises(error, match=re.escape(needle)):
        call()


def test_swapped_views_are_flagged() -> None:
    from handbridge.stereo import default_rig

    rig = default_rig()
    X = np.array([[0.0, 0.0, 0.5], [0.05, 0.02, 0.6], [-0.03, 0.01, 0.55]])
    uv_left, uv_right = rig.project(X)
    assert not rig.behind_cameras(rig.triangulate(uv_left, uv_right)).any()
    with pytest.warns(UserWarning, match="swapped"):
        back = rig.triangulate(uv_right, uv_left)
    assert rig.behind_cameras(back).all()


def test_an_unexpected_exception_is_one_internal_error_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import handbridge.commands.hand as hand_commands

    def boom(args: Any) -> int:
        raise RuntimeError("a bug\nover two lines")

    monkeypatch.setattr(hand_commands, "_model", boom)
    assert main(["hand", "model"]) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: RuntimeError: a bug over two lines" in err
    assert "Traceback" not in err
