"""Demo video: composition of the four panels, mp4 writing, the robot render thread."""

from __future__ import annotations

import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from handbridge.errors import ConfigError, RecordingError
from handbridge.hand import TIP_INDICES, HandModel
from handbridge.hand.stage import HandIK
from handbridge.io.video import DemoComposer, RenderThread, VideoSink, count_video_frames
from handbridge.stereo import default_rig
from handbridge.stereo.frame import StereoFrame


def _result(index: int, with_hand: bool) -> SimpleNamespace:
    rig = default_rig()
    model = HandModel.default()
    wrist = np.eye(4)
    wrist[:3, :3] = [[0, 1, 0], [0, 0, -1], [-1, 0, 0]]  # fingers up, palm to the camera
    wrist[:3, 3] = (0.0, 0.05, 0.5)
    pose = model.neutral_pose(wrist)
    kp = model.forward(pose)
    uv_l, uv_r = rig.project(kp)
    image = np.full((rig.left.height, rig.left.width, 3), 120, np.uint8)
    views = (
        SimpleNamespace(
            contour=uv[[0, *TIP_INDICES]],
            tips=uv[list(TIP_INDICES)],
            tips_seen=np.array([True, True, False, True, True]),
            ellipse=np.array([uv[9, 0], uv[9, 1], 60.0, 30.0, 0.3]),
        )
        for uv in (uv_l, uv_r)
    )
    truth = SimpleNamespace(keypoints_left=kp + 0.003)
    return SimpleNamespace(
        frame=StereoFrame(image, image.copy(), index / 15, index / 15, index, truth=truth),
        observation=SimpleNamespace(views=tuple(views)) if with_hand else None,
        pose=pose if with_hand else None,
        index=index,
        safety="tracking" if with_hand else "holding",
        latency=0.012,
    )


def test_composed_frames_and_video(tmp_path: Path) -> None:
    calls = []

    def robot(w: int, h: int) -> np.ndarray:
        calls.append(threading.current_thread().name)
        return np.full((h, w, 3), (255, 0, 0), np.uint8)  # RGB red

    render = RenderThread(robot)
    composer = DemoComposer(default_rig(), HandIK(HandModel.default()), (160, 120), render)
    assert composer.size == (320, 240)
    image = composer.compose(_result(0, True))
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert tuple(image[200, 300]) == (0, 0, 255), "robot panel, RGB converted to BGR"
    left = image[:120, :160]
    assert (np.abs(left.astype(int) - 120).sum(axis=2) > 60).sum() > 200, "overlays drawn"
    assert all(name.startswith("robot-render") for name in calls), "rendered in its thread"
    out = tmp_path / "v.mp4"
    sink = VideoSink(out, composer, fps=15)
    for i in range(5):
        sink.consume(_result(i, i % 2 == 0))  # frames without a hand too
    sink.close()
    sink.close()
    assert count_video_frames(out) == 5
    with pytest.raises(RecordingError, match="render thread is closed"):
        render(10, 10)


def test_bad_sizes_and_paths(tmp_path: Path) -> None:
    ik = HandIK(HandModel.default())
    with pytest.raises(ConfigError, match="panel size must be even"):
        DemoComposer(default_rig(), ik, (161, 120))
    composer = DemoComposer(default_rig(), ik, (160, 120))
    with pytest.raises(RecordingError, match="does not exist"):
        VideoSink(tmp_path / "no" / "v.mp4", composer)
    assert count_video_frames(tmp_path / "missing.mp4") == 0


def test_threaded_sink_keeps_each_frames_robot_panel_in_order(tmp_path: Path) -> None:
    """The robot panel is taken at consume time (that frame's simulation state), even
    though composing and encoding happen later in the writer thread."""
    state = {"level": 0}

    def robot(w: int, h: int) -> np.ndarray:
        return np.full((h, w, 3), state["level"], np.uint8)

    composer = DemoComposer(default_rig(), HandIK(HandModel.default()), (160, 120), robot)
    out = tmp_path / "order.mp4"
    sink = VideoSink(out, composer, fps=15, queue_size=2)
    levels = [30 * i for i in range(8)]
    for i, level in enumerate(levels):
        state["level"] = level  # the "simulation" moves on right after each frame
        sink.consume(_result(i, True))
    sink.close()
    assert sink.frames == len(levels)
    import cv2

    capture = cv2.VideoCapture(str(out))
    seen = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        seen.append(float(image[130:230, 170:310].mean()))  # inside the robot panel
    capture.release()
    # lossy mp4v and the panel's label shift the grey levels a little; the order stays
    assert len(seen) == len(levels) and np.all(np.diff(seen) > 15), seen


def test_a_failing_writer_is_reported_not_lost(tmp_path: Path) -> None:
    composer = DemoComposer(default_rig(), HandIK(HandModel.default()), (160, 120))

    def broken(result: object, robot_rgb: object = None) -> np.ndarray:
        raise ValueError("no ink")

    composer.compose = broken  # type: ignore[method-assign]
    sink = VideoSink(tmp_path / "x.mp4", composer)
    sink.consume(_result(0, True))
    with pytest.raises(RecordingError, match=r"writing the video .* failed: no ink"):
        for i in range(1, 20):  # raised by a later consume, or at the latest by close
            sink.consume(_result(i, True))
        sink.close()
    sink.close()
    with pytest.raises(ConfigError, match="queue_size must be >= 1"):
        VideoSink(tmp_path / "y.mp4", composer, queue_size=0)
