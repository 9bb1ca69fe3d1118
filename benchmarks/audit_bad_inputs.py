# ruff: noqa: E501  (the case table reads best one case a line)
"""Audit: 100+ bad or edge inputs beyond tests/test_bad_inputs.py, each in its own process.

Plain script: ``python benchmarks/audit_bad_inputs.py [--jobs 2] [--timeout 90] [--only ID]
[--json FILE]``.

Every case runs ``python -m handbridge ...`` (or a short Python snippet against the API or
the bridge) in a fresh process with a timeout and is classified:

- ``error``: non-zero exit, one error line, no traceback (what a bad input must give);
- ``handled``: exit 0 where the case says the input is fine or is handled and flagged
  (the flag, when there is one, must appear in the output);
- ``TRACEBACK``: a Python traceback or an "internal error" line;
- ``EXIT0-GARBAGE``: exit 0 where an error was wanted;
- ``HANG``: still running at the timeout (killed);
- ``VAGUE``: an error, but not one line naming the value; ``REFUSED``: a handled case
  that failed (a fine input refused, or the bridge side died).

Prints one row per case and the counts; exits 1 unless every case is ``error`` or
``handled``. The inputs are made in a temporary folder; loopback only for the bridge.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import textwrap
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
RIG = ROOT / "handbridge" / "data" / "calib" / "default.yaml"


@dataclass(frozen=True)
class Case:
    """One audited input."""

    id: str
    """Short name."""
    argv: str
    """``handbridge`` arguments ({d}: the input folder, {rig}, {shared}), or ``py:`` code."""
    expect: str = "error"
    """"error", or "handled" (exit 0 is right)."""
    needle: str = ""
    """Text the output must hold (the error's named value, or the flag of a handled case)."""


def make_inputs(d: Path) -> None:
    """The bad files the cases name."""
    import cv2

    real = np.load(SHARED / "data" / "human_hand_keypoints_right.npy")[:10]
    np.save(d / "good.npy", real)
    np.save(d / "one_frame_mm.npy", real[0] * 1000)
    np.save(d / "child.npy", real * 0.45)
    np.save(d / "big.npy", real * 1.4)
    np.save(d / "int.npy", (real * 100).astype(np.int64))
    np.save(d / "bool.npy", real > 0)
    np.save(d / "f16.npy", real.astype(np.float16))
    np.save(d / "f32.npy", real.astype(np.float32))
    np.save(d / "4d.npy", real[..., None])
    half = real.copy()
    half[::2] = np.nan
    np.save(d / "half_nan.npy", half)
    one_nan = real.copy()
    one_nan[3, 7, 1] = np.nan
    np.save(d / "one_nan.npy", one_nan)
    np.save(d / "left.npy", real * np.array([-1.0, 1.0, 1.0]))
    spiky = real.copy()
    spiky[5] *= 50  # one frame of garbage among good frames
    np.save(d / "spiky.npy", spiky)
    np.save(d / "wrist_only.npy", np.repeat(real[:, :1], 21, axis=1))
    np.save(d / "huge_values.npy", np.full((2, 21, 3), 1e308))
    with (d / "truncated.npy").open("wb") as f:
        np.save(f, real)
    data = (d / "truncated.npy").read_bytes()
    (d / "truncated.npy").write_bytes(data[: len(data) // 2])
    np.savez(d / "ik_out.npz", angles=np.zeros((4, 20)), valid=np.ones(4, bool))
    np.savez(d / "poses_inf.npz", joint_angles=np.full((3, 20), np.inf))
    np.savez(d / "poses_huge.npz", joint_angles=np.full((3, 20), 1e6))
    np.savez(d / "poses_3d.npz", joint_angles=np.zeros((3, 20, 1)))
    (d / "zip.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 40)
    (d / "a_file").write_text("x")
    (d / "tags.yaml").write_text("side: !!python/object/apply:os.system ['echo hi']\n")
    (d / "unknown_key.yaml").write_text("side: right\nhandlength: 0.18\n")
    (d / "hand_len.yaml").write_text("side: right\nhand_length: 5\n")
    (d / "list.yaml").write_text("- 1\n- 2\n")
    rig = RIG.read_text()
    (d / "rig_json.json").write_text("{not json")
    (d / "rig_K2x2.yaml").write_text(
        rig.replace(
            "rows: 3\n   cols: 3\n   dt: d\n   data: [ 415",
            "rows: 2\n   cols: 2\n   dt: d\n   data: [ 415",
            1,
        )
    )
    (d / "rig_D7.yaml").write_text(
        rig.replace(
            "cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]",
            "cols: 7\n   dt: d\n   data: [ 0., 0., 0., 0., 0., 0., 0. ]",
            1,
        )
    )
    (d / "rig_Dnan.yaml").write_text(
        rig.replace("data: [ 0., 0., 0., 0., 0. ]", "data: [ .nan, 0., 0., 0., 0. ]", 1)
    )
    (d / "rig_wfloat.yaml").write_text(rig.replace("image_width: 640", "image_width: 640.5"))
    (d / "rig_wtext.yaml").write_text(rig.replace("image_width: 640", "image_width: wide"))
    (d / "rig_T_mm.yaml").write_text(rig.replace("-0.12, 0., 0.", "-120., 0., 0."))
    (d / "rig_T_tiny.yaml").write_text(rig.replace("-0.12, 0., 0.", "-1e-9, 0., 0."))
    (d / "rig_R_refl.yaml").write_text(
        rig.replace(
            "data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]",
            "data: [ -1., 0., 0., 0., 1., 0., 0., 0., 1. ]",
            1,
        )
    )
    (d / "rig_height.yaml").write_text(rig.replace("image_height: 480", "image_height: -480"))
    (d / "rig_binary.yaml").write_bytes(os.urandom(2000))
    (d / "ros_left.yaml").write_text(
        "image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3}\n"
    )
    for name in ("gray", "mismatch", "tiny"):
        for side in ("left", "right"):
            (d / name / side).mkdir(parents=True)
    ramp = np.tile((np.arange(640) // 3).astype(np.uint8)[None], (480, 1))
    colour = np.zeros((480, 640, 3), np.uint8)
    colour[100:300, 200:400] = (60, 120, 200)
    for i in range(2):
        cv2.imwrite(str(d / "gray" / "left" / f"{i:06d}.png"), ramp)
        cv2.imwrite(str(d / "gray" / "right" / f"{i:06d}.png"), ramp)
        cv2.imwrite(str(d / "mismatch" / "left" / f"{i:06d}.png"), colour)
        cv2.imwrite(str(d / "mismatch" / "right" / f"{i:06d}.png"), colour[:240, :320])
        cv2.imwrite(str(d / "tiny" / "left" / f"{i:06d}.png"), colour[:20, :20])
        cv2.imwrite(str(d / "tiny" / "right" / f"{i:06d}.png"), colour[:20, :20])
    (d / "fake.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(500))
    (d / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    (d / "empty.mcap").write_bytes(b"")
    (d / "existing.mcap").write_bytes(b"keep me")
    (d / "skin_bad.npz").write_bytes((d / "ik_out.npz").read_bytes())
    (d / "keys_file").write_text("not a key folder")


def _bridge_snippet(body: str) -> str:
    """A snippet with a raw PUB on loopback and a Subscriber; ``body`` sends and checks."""
    return (
        "py:"
        + textwrap.dedent(
            """
        import json, time, zmq, numpy as np
        from handbridge.io.bridge import Subscriber, encode_message
        from handbridge.retarget.command import RobotCommand
        ctx = zmq.Context(); raw = ctx.socket(zmq.PUB); raw.setsockopt(zmq.LINGER, 0)
        url = "tcp://127.0.0.1:%d" % raw.bind_to_random_port("tcp://127.0.0.1")
        good = encode_message("command", RobotCommand("t", ("a",), np.zeros(1), np.zeros(1),
                              0.0, True, index=1).to_record(), 0.0, 1)
        env = json.loads(good[1])
        sub = Subscriber(url, kinds=("command", "heartbeat"), max_bytes=1 << 16)
        def wait_good(timeout=5.0):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                raw.send_multipart(good)
                if sub.receive(timeout=0.05) is not None:
                    return True
            return False
        assert wait_good(), "no link"
        """
        )
        + textwrap.dedent(body)
        + textwrap.dedent(
            """
        time.sleep(0.3)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:  # read everything queued (good ones sent before)
            sub.receive(timeout=0.05)
        stats = sub.stats
        ok = wait_good()
        print("alive" if ok else "DEAD", "dropped", stats.dropped, "reconnects", stats.reconnects)
        sub.close(); raw.close(0); ctx.term()
        raise SystemExit(0 if ok else 5)
        """
        )
    )


def cases() -> list[Case]:
    """The audited inputs (none repeats a case of tests/test_bad_inputs.py)."""
    ik = "hand ik --out {d}/o.npz --keypoints {d}/"
    rt = "retarget --robot allegro --out {d}/q.npz --keypoints {d}/"
    rtp = "retarget --robot allegro --out {d}/q.npz --poses {d}/"
    c = [
        # hand ik / hand model
        Case("ik-one-frame-mm", ik + "one_frame_mm.npy", needle="millimetres"),
        Case("ik-child-0.45x", ik + "child.npy", needle="m long"),
        Case("ik-big-1.4x", ik + "big.npy", "handled"),
        Case("ik-int-cm", ik + "int.npy", needle="centimetres"),
        Case("ik-bool", ik + "bool.npy", needle="keypoints"),
        Case("ik-float16", ik + "f16.npy", "handled"),
        Case("ik-float32", ik + "f32.npy", "handled"),
        Case("ik-4d", ik + "4d.npy", needle="(10, 21, 3, 1)"),
        Case("ik-half-nan", ik + "half_nan.npy", "handled", "5/10 frames"),
        Case("ik-one-nan", ik + "one_nan.npy", "handled", "9/10 frames"),
        Case("ik-left-as-right", ik + "left.npy", "handled", "look like a left hand"),
        Case("ik-spiky-frame", ik + "spiky.npy", "handled", "9/10 frames"),
        Case("ik-wrist-only", ik + "wrist_only.npy", needle="degenerate"),
        Case("ik-1e308", ik + "huge_values.npy", needle="keypoints"),
        Case("ik-truncated", ik + "truncated.npy", needle="truncated.npy"),
        Case("ik-bad-zip", ik + "zip.npz", needle="zip.npz"),
        Case("ik-dev-null-in", "hand ik --out {d}/o.npz --keypoints /dev/null", needle="/dev/null"),
        Case("ik-dev-null-out", "hand ik --keypoints {d}/good.npy --out /dev/null", needle="regular file"),
        Case("ik-proc-out", "hand ik --keypoints {d}/good.npy --out /proc/self/x.npz", needle="not writable"),
        Case("ik-out-dot", "hand ik --keypoints {d}/good.npy --out .", needle="not a file name"),
        Case("ik-coupling-neg", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --coupling -0.5", needle="-0.5"),
        Case("ik-coupling-1", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --coupling 1", "handled"),
        Case("ik-side-both", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --side both", needle="invalid choice"),
        Case("ik-fit-bogus", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --fit bones", needle="invalid choice"),
        Case("ik-hand-inf", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --hand-length inf", needle="inf"),
        Case("ik-hand-0.05", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --hand-length 0.05", needle="0.05"),
        Case("ik-config-tags", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --config {d}/tags.yaml", needle="tags.yaml"),
        Case("ik-config-key", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --config {d}/unknown_key.yaml", needle="handlength"),
        Case("ik-config-len", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --config {d}/hand_len.yaml", needle="5"),
        Case("ik-config-list", "hand ik --keypoints {d}/good.npy --out {d}/o.npz --config {d}/list.yaml", needle="got list"),
        Case("model-coupling-nan", "hand model --coupling nan", needle="nan"),
        Case("model-hand-text", "hand model --hand-length big", needle="invalid float"),
        Case("hand-no-sub", "hand", needle=""),
        # retarget
        Case("rt-half-nan", rt + "half_nan.npy --json", "handled", '"held"'),
        Case("rt-left-as-right", rt + "left.npy --json", "handled", "look like a left hand"),
        Case("rt-child", rt + "child.npy", needle="m long"),
        Case("rt-4d", rt + "4d.npy", needle="(10, 21, 3, 1)"),
        Case("rt-truncated", rt + "truncated.npy", needle="truncated.npy"),
        Case("rt-method-bogus", rt + "good.npy --method magic", needle="invalid choice"),
        Case("rt-right-kp-left-robot", "retarget --robot leap --side left --out {d}/q.npz --keypoints {d}/good.npy", "handled", "look like a right hand"),
        Case("rt-config-tags", "retarget --robot allegro --config {d}/tags.yaml --out {d}/q.npz --keypoints {d}/good.npy", needle="tags.yaml"),
        Case("rt-config-list", "retarget --robot allegro --config {d}/list.yaml --out {d}/q.npz --keypoints {d}/good.npy", needle="list.yaml"),
        Case("rt-poses-ik-out", rtp + "ik_out.npz --json", "handled"),
        Case("rt-poses-inf", rtp + "poses_inf.npz", needle="no frame has finite"),
        Case("rt-poses-huge", rtp + "poses_huge.npz", needle="radians"),
        Case("rt-poses-3d", rtp + "poses_3d.npz", needle="(3, 20, 1)"),
        Case("rt-poses-mcap", rtp + "junk.mcap", needle="junk.mcap"),
        Case("rt-both-inputs", rt + "good.npy --poses {d}/ik_out.npz", needle="not allowed"),
        Case("rt-out-dev-null", "retarget --robot allegro --keypoints {d}/good.npy --out /dev/null", needle="regular file"),
        Case("rt-gripper-mm", "retarget --robot robotiq_2f85 --out {d}/q.npz --keypoints {d}/one_frame_mm.npy", needle="millimetres"),
        # calib
        Case("show-rig-json", "calib show {d}/rig_json.json", needle="rig_json.json"),
        Case("show-K2x2", "calib show {d}/rig_K2x2.yaml", needle="K"),
        Case("show-D7", "calib show {d}/rig_D7.yaml", needle="7"),
        Case("show-Dnan", "calib show {d}/rig_Dnan.yaml", needle="nan"),
        Case("show-wfloat", "calib show {d}/rig_wfloat.yaml", needle="640.5"),
        Case("show-wtext", "calib show {d}/rig_wtext.yaml", needle="rig_wtext.yaml"),
        Case("show-T-mm", "calib show {d}/rig_T_mm.yaml", needle="baseline"),
        Case("show-T-tiny", "calib show {d}/rig_T_tiny.yaml", needle="baseline"),
        Case("show-R-reflection", "calib show {d}/rig_R_refl.yaml", needle="rotation"),
        Case("show-height-neg", "calib show {d}/rig_height.yaml", needle="-480"),
        Case("show-binary", "calib show {d}/rig_binary.yaml", needle="rig_binary.yaml"),
        Case("show-dir", "calib show {d}", needle=""),
        Case("show-ros-missing-right", "calib show {d}/ros_left.yaml --ros-right {d}/none.yaml", needle="ros_left.yaml"),
        Case("show-ros-bad", "calib show {d}/ros_left.yaml --ros-right {d}/ros_left.yaml", needle="ros_left.yaml"),
        Case("calib-left-only", "calib calibrate --left-glob '{d}/*.png' --out {d}/r.yaml", needle="--right-glob"),
        Case("calib-glob-none", "calib calibrate --left-glob '{d}/*.zzz' --right-glob '{d}/*.yyy' --out {d}/r.yaml", needle="zzz"),
        Case("calib-board-3d", "calib calibrate --pairs {shared}/data/stereo_chessboard --board 9x6x2 --out {d}/r.yaml", needle="9x6x2"),
        Case("calib-square-huge", "calib calibrate --pairs {shared}/data/stereo_chessboard --square 1e9 --out {d}/r.yaml", needle="baseline"),
        Case("calib-out-dev-null", "calib calibrate --pairs {shared}/data/stereo_chessboard --out /dev/null", needle="/dev/null"),
        # render
        Case("render-waving-object", "render --sequence waving --object --frames 2 --out {d}/r", needle="waving"),
        Case("render-side", "render --sequence waving --frames 2 --side up --out {d}/r", needle="'up'"),
        Case("render-background", "render --sequence waving --frames 2 --background space --out {d}/r", needle="space"),
        Case("render-blur", "render --sequence waving --frames 2 --blur -1 --out {d}/r", needle="-1"),
        Case("render-offset-nan", "render --sequence waving --frames 2 --time-offset nan --out {d}/r", needle="nan"),
        Case("render-fps-inf", "render --sequence waving --frames 2 --fps inf --out {d}/r", needle="inf"),
        Case("render-frames-100001", "render --sequence waving --frames 100001 --out {d}/r", needle="100001"),
        Case("render-wb-nan", "render --sequence waving --frames 2 --wb-drift nan --out {d}/r", needle="nan"),
        Case("render-drift-inf", "render --sequence waving --frames 2 --drift inf --out {d}/r", needle="inf"),
        Case("render-out-empty", "render --sequence waving --frames 2 --out ''", needle="not a file name"),
        Case("render-rig-D7", "render --sequence waving --frames 2 --rig {d}/rig_D7.yaml --out {d}/r", needle="7"),
        Case("render-all-dropped", "render --sequence waving --frames 2 --drop-rate 1 --out {d}/r", needle="drop_rate"),
        # track / eval / skin
        Case("track-gray", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} --out {d}/p.npz", needle="grayscale"),
        Case("track-size-mismatch", "track --left {d}/mismatch/left --right {d}/mismatch/right --calib {rig} --out {d}/p.npz", needle="320"),
        Case("track-tiny", "track --left {d}/tiny/left --right {d}/tiny/right --calib {rig} --out {d}/p.npz", needle="20"),
        Case("track-fake-mp4", "track --left {d}/fake.mp4 --right {d}/fake.mp4 --calib {rig} --out {d}/p.npz", needle="fake.mp4"),
        Case("track-method", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} --out {d}/p.npz --method sift", needle="invalid choice"),
        Case("track-calib-missing", "track --left {d}/gray/left --right {d}/gray/right --calib {d}/none.yaml --out {d}/p.npz", needle="none.yaml"),
        Case("track-skin-wrong", "track --left {d}/mismatch/left --right {d}/mismatch/right --calib {rig} --out {d}/p.npz --skin {d}/skin_bad.npz", needle="skin_bad.npz"),
        Case("track-out-dev-null", "track --left {d}/gray/left --right {d}/gray/right --calib {rig} --out /dev/null", needle="regular file"),
        Case("eval-sequence", "eval --sequences moonwalk --frames 2", needle="moonwalk"),
        Case("eval-frames", "eval --sequences waving --frames 0", needle="0"),
        Case("eval-rig", "eval --sequences waving --frames 2 --rig {d}/rig_T_mm.yaml", needle="baseline"),
        Case("skin-frames", "skin train --frames 0 --out {d}/s.npz", needle="0"),
        Case("skin-images-only", "skin train --images {d}/gray/left --out {d}/s.npz", needle="--masks"),
        Case("skin-out-dev-null", "skin train --out /dev/null", needle="regular file"),
        # record / replay / export
        Case("record-exists", "record --synthetic waving --frames 2 --out {d}/existing.mcap", needle="already exists"),
        Case("record-images", "record --synthetic waving --frames 2 --images gif --out {d}/c.mcap", needle="invalid choice"),
        Case("record-sync-nan", "record --camera 0,1 --sync-ms nan --frames 2 --out {d}/c.mcap", needle=""),
        Case("record-camera-text", "record --camera a,b --frames 2 --out {d}/c.mcap", needle="a,b"),
        Case("replay-junk", "replay {d}/junk.mcap", needle="junk.mcap"),
        Case("replay-empty", "replay {d}/empty.mcap", needle="empty.mcap"),
        Case("replay-dir", "replay {d}", needle=""),
        Case("export-junk", "export {d}/junk.mcap --out {d}/x.hdf5", needle="junk.mcap"),
        Case("export-none", "export --out {d}/x.hdf5", needle="required"),
        Case("export-out-dev-null", "export {d}/junk.mcap --out /dev/null", needle="/dev/null"),
        # serve / sim / demo / teleop
        Case("serve-port-big", "serve --synthetic waving --port 70000", needle="70000"),
        Case("serve-port-neg", "serve --synthetic waving --port -1", needle="-1"),
        Case("serve-make-keys-file", "serve --make-keys {d}/a_file", needle="a_file"),
        Case("serve-keys-file", "serve --synthetic waving --bind tcp://0.0.0.0:5931 --keys {d}/keys_file", needle="keys_file"),
        Case("serve-sequence", "serve --synthetic moonwalk --frames 2 --port 5932", needle="moonwalk"),
        Case("sim-connect-text", "sim --connect hello", needle="hello"),
        Case("sim-connect-noport", "sim --connect tcp://127.0.0.1", needle="port"),
        Case("sim-robot", "sim --connect tcp://127.0.0.1:5933 --robot r2d2", needle="r2d2"),
        Case("sim-scene", "sim --connect tcp://127.0.0.1:5933 --scene moon", needle="moon"),
        Case("sim-keys-missing", "sim --connect tcp://127.0.0.1:5933 --keys {d}/nowhere", needle="nowhere"),
        Case("sim-idle-huge", "sim --connect tcp://127.0.0.1:5933 --idle 1e12", needle="1000000000000"),
        Case("sim-nothing", "sim --connect tcp://127.0.0.1:5934 --idle 1 --json", "handled", '"received": 0'),
        Case("demo-robot", "demo --frames 2 --robot r2d2 --no-video", needle="r2d2"),
        Case("demo-sequence", "demo --frames 2 --sequence moonwalk --no-video", needle="moonwalk"),
        Case("demo-hand", "demo --frames 2 --hand-length 0 --no-video", needle="0"),
        Case("demo-velocity", "demo --frames 2 --max-velocity nan --no-video", needle="nan"),
        Case("demo-panel-zero", "demo --frames 2 --panel 0x0", needle="0x0"),
        Case("teleop-camera", "teleop --camera 0 --viewer off", needle="0"),
        Case("teleop-videos-missing", "teleop {d}/a.mp4 {d}/b.mp4 --viewer off", needle="a.mp4"),
        # Python API
        Case("api-inverse-tips", "py:from handbridge.hand import HandModel; import numpy as np; HandModel.default().inverse(np.zeros((4, 3)), np.eye(4))", needle="(4, 3)"),
        Case("api-inverse-nan-palm", "py:from handbridge.hand import HandModel; import numpy as np; m = HandModel.default(); m.inverse(np.ones((5, 3)) * 0.1, np.full((4, 4), np.nan))", needle="palm"),
        Case("api-random-angles-neg", "py:from handbridge.hand import HandModel; import numpy as np; HandModel.default().random_angles(np.random.default_rng(0), -1)", needle="-1"),
        Case("api-pose-record", "py:from handbridge.hand.pose import HandPose; HandPose.from_record({'type': 'HandPose'})", needle="lacks"),
        Case("api-command-flag", "py:from handbridge.retarget.command import RobotCommand; import numpy as np; RobotCommand('x', ('a',), np.zeros(1), np.zeros(1), 0.0, True, flags=('boom',))", needle="boom"),
        Case("api-state-record", "py:from handbridge.sim.state import SimState; SimState.from_record({'x': 1})", needle="SimState"),
        Case("api-array-object", "py:from handbridge.serial import array_from_record; array_from_record({'dtype': 'object', 'shape': [1], 'b64': ''})", needle="object"),
        Case("api-endpoint", "py:from handbridge.io.bridge import parse_endpoint; parse_endpoint('tcp://[::1')", needle="::1"),
        Case("api-sub-max-bytes", "py:from handbridge.io.bridge import Subscriber; Subscriber('tcp://127.0.0.1:5935', max_bytes=10)", needle="10"),
        Case("api-keys-role", "py:from handbridge.io.bridge import CurveKeys; CurveKeys.load('.', 'admin')", needle="admin"),
        Case("api-rig-dir", "py:from handbridge.stereo import StereoRig; StereoRig.load('/tmp')", needle="/tmp"),
        Case("api-fovy-0", "py:from handbridge.stereo.camera import CameraIntrinsics; CameraIntrinsics.from_fovy(0.0, 640, 480)", needle="0"),
        Case("api-triangulate-len", "py:from handbridge.stereo import default_rig; import numpy as np; default_rig().triangulate(np.zeros((3, 2)), np.zeros((2, 2)))", needle="3 left"),
        Case("api-hand-config-bool", "py:from handbridge.hand.config import HandModelConfig; HandModelConfig(hand_length=True)", needle="True"),
        Case("api-synth-fps-nan", "py:from handbridge.render.source import SyntheticConfig; SyntheticConfig(fps=float('nan'))", needle="nan"),
        Case("api-image-nan", "py:from handbridge.vision.tracker import check_image; import numpy as np; check_image(np.full((480, 640, 3), np.nan), (640, 480), 'left')", needle="NaN"),
        Case("api-config-side", "py:from handbridge.retarget import config_for; config_for('allegro', 'middle')", needle="middle"),
        Case("api-keypoints-complex", "py:from handbridge.hand import HandModel; import numpy as np; HandModel.default().fit(np.zeros((21, 3), complex))", needle="complex"),
        # bridge, receiving side (the subscriber must survive and count)
        Case("bridge-1000-random", _bridge_snippet("import os\nfor _ in range(1000): raw.send_multipart([b'hb.command', os.urandom(200)])\n"), "handled", "alive"),
        Case("bridge-3MB", _bridge_snippet("raw.send_multipart([b'hb.command', b' ' * (3 << 20)])\n"), "handled", "'oversize': 1"),
        Case("bridge-depth-17", _bridge_snippet("raw.send_multipart([b'hb.command', json.dumps(dict(env, body={'x': [[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]})).encode()])\n"), "handled", "'depth': 1"),
        Case("bridge-20k-values", _bridge_snippet("raw.send_multipart([b'hb.command', json.dumps(dict(env, body={'x': [0] * 20000})).encode()])\n"), "handled", "alive"),
        Case("bridge-dup-keys", _bridge_snippet("raw.send_multipart([b'hb.command', good[1][:-1] + b',\"v\":2}'])\n"), "handled", "alive"),
        Case("bridge-surrogates", _bridge_snippet("raw.send_multipart([b'hb.command', good[1].replace(b'\"t\"', b'\"\\\\ud800\"')])\n"), "handled", "'envelope': 1"),
        Case("bridge-nul", _bridge_snippet("raw.send_multipart([b'hb.command', b'\\x00' * 100])\n"), "handled", "'json': 1"),
        Case("bridge-seq-2**53+1", _bridge_snippet("raw.send_multipart([b'hb.command', good[1].replace(b'\"seq\":1', b'\"seq\":9007199254740993')])\n"), "handled", "'number': 1"),
        Case("bridge-t-1e308", _bridge_snippet("raw.send_multipart([b'hb.command', good[1].replace(b'\"t\":0.0', b'\"t\":1e308')])\n"), "handled", "alive"),
        Case("bridge-heartbeat-body", _bridge_snippet("raw.send_multipart([b'hb.heartbeat', json.dumps(dict(env, kind='heartbeat')).encode()])\n"), "handled", "'body': 1"),
        Case("bridge-huge-topic", _bridge_snippet("raw.send_multipart([b'hb.' + b'x' * 60000, good[1]])\n"), "handled", "'topic': 1"),
        Case("bridge-100-frames", _bridge_snippet("raw.send_multipart([b'hb.command'] * 100)\n"), "handled", "'frames': 1"),
        Case("bridge-q-nan", _bridge_snippet("from handbridge.serial import array_to_record\nraw.send_multipart([b'hb.command', json.dumps(dict(env, body=dict(env['body'], q=array_to_record(np.array([np.nan]))))).encode()])\n"), "handled", "alive"),
        # bridge, sending side
        Case("bridge-subscription-flood", "py:" + textwrap.dedent("""
            import time, zmq, os
            from handbridge.io.bridge import Publisher, Subscriber
            from handbridge.retarget.command import RobotCommand
            import numpy as np
            pub = Publisher('tcp://127.0.0.1:0')
            ctx = zmq.Context(); x = ctx.socket(zmq.XSUB); x.setsockopt(zmq.LINGER, 0); x.connect(pub.url)
            for i in range(20000): x.send(b'\\x01' + os.urandom(16))
            time.sleep(1.0)
            c = RobotCommand('t', ('a',), np.zeros(1), np.zeros(1), 0.0, True)
            sub = Subscriber(pub.url, kinds=('command',))
            end = time.monotonic() + 5; got = None
            while got is None and time.monotonic() < end:
                pub.publish('command', c, 0.0, 1); got = sub.receive(timeout=0.05)
            print('alive' if got else 'DEAD'); os._exit(0 if got else 5)
            """), "handled", "alive"),
        Case("bridge-publish-nan", "py:from handbridge.io.bridge import encode_message; encode_message('command', {'x': float('nan')}, 0.0, 1)", needle="strict JSON"),
        Case("bridge-publish-kind", "py:from handbridge.io.bridge import Publisher; p = Publisher('tcp://127.0.0.1:0'); p.publish('secret', {}, 0.0, 1)", needle="secret"),
    ]  # fmt: skip
    return c


def run_case(case: Case, d: Path, timeout: float) -> dict:
    """Run one case; returns its row."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    env.setdefault("MENAGERIE_ROOT", str(SHARED / "menagerie"))
    if case.argv.startswith("py:"):
        code = (
            "import sys\nfrom handbridge.errors import HandbridgeError\ntry:\n"
            + textwrap.indent(case.argv[3:], "    ")
            + "\nexcept HandbridgeError as exc:\n    print('error:', exc, file=sys.stderr)\n"
            "    sys.exit(1)\n"
        )
        cmd = [sys.executable, "-c", code]
    else:
        text = case.argv.format(d=d, rig=RIG, shared=SHARED)
        cmd = [sys.executable, "-m", "handbridge", *shlex.split(text)]
    try:
        done = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=str(d), check=False
        )
    except subprocess.TimeoutExpired:
        return {"id": case.id, "expect": case.expect, "outcome": "HANG", "rc": None, "line": ""}
    out, err = done.stdout, done.stderr
    # Progress bars, FFmpeg's own log lines ("[mov,mp4 @ 0x...] ...") and TensorFlow Lite's
    # start-up line (the MediaPipe detector) are not handbridge's.
    lines = [
        ln
        for ln in err.splitlines()
        if ln.strip() and "%|" not in ln and ln[:1] != "[" and not ln.startswith("INFO: Created")
    ]
    last = lines[-1] if lines else (out.strip().splitlines() or [""])[-1]
    if "Traceback" in err or "internal error" in err:
        outcome = "TRACEBACK"
    elif done.returncode == 0:
        if case.expect == "handled" and case.needle in out + err:
            outcome = "handled"
        else:
            outcome = "EXIT0-GARBAGE"
    elif case.expect == "handled":
        outcome = "REFUSED"  # a fine input refused, or the bridge side died
    else:
        errors = [ln for ln in lines if not ln.startswith(("warning:", "WARNING "))]
        one_line = len(errors) == 1 or done.returncode == 2
        outcome = "error" if one_line and case.needle in err else "VAGUE"
    return {"id": case.id, "expect": case.expect, "outcome": outcome, "rc": done.returncode,
            "line": last[:140]}  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=90.0)
    parser.add_argument("--only", default=None, help="run the cases whose id contains this")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args()
    chosen = [c for c in cases() if args.only is None or args.only in c.id]
    with tempfile.TemporaryDirectory(prefix="hb-audit-") as tmp:
        d = Path(tmp)
        make_inputs(d)
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            rows = list(pool.map(lambda c: run_case(c, d, args.timeout), chosen))
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["outcome"]] = counts.get(row["outcome"], 0) + 1
        print(
            f"{row['id']:<26} {row['expect']:<8} {row['outcome']:<14} {row['rc']!s:>4}  {row['line']}"
        )
    print(f"\n{len(rows)} cases: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    if args.json is not None:
        args.json.write_text(json.dumps({"counts": counts, "rows": rows}, indent=1))
    return 0 if set(counts) <= {"error", "handled"} else 1


if __name__ == "__main__":
    sys.exit(main())
