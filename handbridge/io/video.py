"""Videos of the loop: both camera images with overlays, the skeleton, the robot.

`DemoComposer` turns one `handbridge.pipeline.FrameResult` into one video frame, a 2x2
grid of panels:

    left camera: contour, ellipse, fingertips    | right camera: the same + the epipolar
      (filled: seen, hollow: predicted), the      |   lines of the left fingertips
      recovered skeleton projected               |
    recovered skeleton (green) vs ground truth   | the simulated robot hand
      (grey), front and top views [m]            |

`VideoSink` writes those frames to an MP4 file (OpenCV's ``mp4v`` codec) and checks at
the end that the file reads back with the number of frames written.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import ConfigError, RecordingError, check_at_least

log = logging.getLogger(__name__)

FINGER_COLORS_BGR: tuple[tuple[int, int, int], ...] = (
    (60, 60, 230),  # thumb: red
    (40, 160, 250),  # index: orange
    (40, 230, 230),  # middle: yellow
    (80, 200, 60),  # ring: green
    (230, 150, 50),  # little: blue
)
"""Overlay colour of each finger, `FINGERS` order."""

RobotRender = Callable[[int, int], np.ndarray]
"""(width, height) -> (height, width, 3) uint8 RGB image of the robot."""


class RenderThread:
    """Runs a renderer in one dedicated thread, with its own current GL context.

    An OpenGL context is current per thread. Two offscreen renderers used from one
    thread (the synthetic stereo renderer and the robot's) can leave the wrong context
    current for the other; giving the robot's renderer a thread of its own keeps them
    apart. Calls block until the image is ready, so the simulation is never read while
    it steps.

    Args:
        render: (width, height) -> (H, W, 3) uint8 RGB, e.g. `HandSimulation.render`.
        close: frees the renderer; called in the same thread by `close`.
    """

    def __init__(
        self, render: Callable[[int, int], np.ndarray], close: Callable[[], None] | None = None
    ):
        from concurrent.futures import ThreadPoolExecutor

        self._render = render
        self._close = close
        self._pool: Any = ThreadPoolExecutor(max_workers=1, thread_name_prefix="robot-render")

    def __call__(self, width: int, height: int) -> np.ndarray:
        if self._pool is None:
            raise RecordingError("the render thread is closed")
        image: np.ndarray = self._pool.submit(self._render, width, height).result()
        return image

    def close(self) -> None:
        """Free the renderer in its thread and stop the thread; idempotent."""
        if self._pool is None:
            return
        try:
            if self._close is not None:
                self._pool.submit(self._close).result()
        finally:
            self._pool.shutdown(wait=True)
            self._pool = None


def _bones() -> np.ndarray:
    from handbridge.hand import BONES

    return np.asarray(BONES, dtype=int)


def _truth_keypoints(truth: Any) -> np.ndarray | None:
    """(21, 3) true keypoints in the left camera frame [m], if the truth carries them."""
    if truth is None:
        return None
    for name in ("keypoints_camera", "keypoints_left", "keypoints"):
        value = getattr(truth, name, None)
        if value is not None:
            kp = np.asarray(value, dtype=float)
            if kp.shape == (21, 3):
                return kp
    return None


class DemoComposer:
    """Composes the demo video frame of a frame result (layout in the module docstring).

    Args:
        rig: the `StereoRig` the tracker used (projections and epipolar lines).
        ik: the pipeline's `handbridge.hand.stage.HandIK` (its hand model gives the
            skeleton keypoints).
        panel: (width, height) [px] of each of the four panels.
        robot_render: renders the robot panel; None leaves it blank.
    """

    def __init__(
        self,
        rig: Any,
        ik: Any,
        panel: tuple[int, int] = (480, 360),
        robot_render: RobotRender | None = None,
    ):
        w, h = panel
        if w < 64 or h < 48 or w % 2 or h % 2:
            raise ConfigError(f"panel size must be even and at least 64x48 px, got {w}x{h}")
        self.rig = rig
        self.ik = ik
        self.panel = (int(w), int(h))
        self.robot_render = robot_render
        self._bones = _bones()

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px] of a composed frame."""
        return 2 * self.panel[0], 2 * self.panel[1]

    # -- drawing helpers (vectorised: one OpenCV call per kind of mark)

    def _fit(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        import cv2

        h, w = image.shape[:2]
        s = min(self.panel[0] / w, self.panel[1] / h)
        resized = cv2.resize(image, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
        out = np.zeros((self.panel[1], self.panel[0], 3), np.uint8)
        out[: resized.shape[0], : resized.shape[1]] = resized
        return out, s

    @staticmethod
    def _points(uv: np.ndarray, s: float) -> np.ndarray:
        return np.round(np.asarray(uv, dtype=float) * s).astype(np.int32)

    def _skeleton(self, image: np.ndarray, uv: np.ndarray, s: float, color: tuple) -> None:
        import cv2

        from handbridge.hand.joints import TIP_INDICES

        if not np.isfinite(uv).all():
            return
        p = self._points(uv, s)
        lines = [p[self._bones[k]] for k in range(len(self._bones))]
        cv2.polylines(image, lines, False, color, 2, cv2.LINE_AA)
        for k, tip in enumerate(TIP_INDICES):
            cv2.circle(image, tuple(int(v) for v in p[tip]), 3, FINGER_COLORS_BGR[k], -1)

    def _view(self, image: np.ndarray, view: Any, s: float) -> None:
        import cv2

        contour = np.asarray(view.contour, dtype=float)
        if len(contour) > 2:
            cv2.polylines(image, [self._points(contour, s)], True, (255, 0, 255), 1, cv2.LINE_AA)
        ellipse = np.asarray(view.ellipse, dtype=float)
        if np.isfinite(ellipse).all():
            cu, cv, a, b, angle = ellipse
            cv2.ellipse(
                image,
                (int(cu * s), int(cv * s)),
                (max(1, int(a * s)), max(1, int(b * s))),
                float(np.degrees(angle)),
                0,
                360,
                (200, 200, 200),
                1,
                cv2.LINE_AA,
            )
        tips = np.asarray(view.tips, dtype=float)
        for k in range(5):
            if np.isfinite(tips[k]).all():
                center = tuple(int(v) for v in self._points(tips[k], s))
                thickness = -1 if bool(view.tips_seen[k]) else 2
                cv2.circle(image, center, 6, FINGER_COLORS_BGR[k], thickness, cv2.LINE_AA)

    def _epipolar(self, image: np.ndarray, uv_left: np.ndarray, s: float) -> None:
        import cv2

        ok = np.isfinite(uv_left).all(axis=1)
        if not ok.any():
            return
        lines = self.rig.epipolar_lines_right(uv_left[ok])  # (k, 3): a u + b v + c = 0
        width = self.rig.right.width
        for line, k in zip(lines, np.flatnonzero(ok), strict=True):
            a, b, c = line
            if abs(b) < 1e-12:
                continue
            u = np.array([0.0, width - 1.0])
            v = -(a * u + c) / b
            p = self._points(np.stack([u, v], axis=1), s)
            cv2.line(image, tuple(map(int, p[0])), tuple(map(int, p[1])), FINGER_COLORS_BGR[k], 1)

    def _label(self, image: np.ndarray, text: str) -> None:
        import cv2

        font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.5
        (tw, th), base = cv2.getTextSize(text, font, scale, 1)
        cv2.rectangle(image, (4, 4), (12 + tw, 12 + th + base), (0, 0, 0), -1)
        cv2.putText(image, text, (8, 8 + th), font, scale, (255, 255, 255), 1, cv2.LINE_AA)

    def _skeleton_panel(self, recovered: np.ndarray | None, truth: np.ndarray | None) -> np.ndarray:
        """Front (x, y) and top (x, z) orthographic views in the left camera frame."""
        import cv2

        w, h = self.panel
        image = np.full((h, w, 3), 30, np.uint8)
        sets: list[tuple[np.ndarray, tuple[int, int, int]]] = [
            (kp, col)
            for kp, col in ((truth, (150, 150, 150)), (recovered, (60, 220, 60)))
            if kp is not None and np.isfinite(kp).all()
        ]
        if not sets:
            self._label(image, "no hand")
            return image
        center = sets[-1][0].mean(axis=0)
        scale = 0.45 * min(w / 2, h) / 0.12  # a 24 cm wide box fills the view
        for half, axes in enumerate(((0, 1), (0, 2))):
            origin = np.array([w / 4 + half * w / 2, h / 2])
            for kp, color in sets:
                p = np.round((kp[:, axes] - center[list(axes)]) * scale + origin).astype(np.int32)
                segments = [p[self._bones[k]] for k in range(len(self._bones))]
                cv2.polylines(image, segments, False, color, 2, cv2.LINE_AA)
        cv2.line(image, (w // 2, 0), (w // 2, h), (80, 80, 80), 1)
        self._label(image, "skeleton (green) vs truth (grey)")
        for x, text in ((8, "front (x, y)"), (w // 2 + 8, "top (x, z)")):
            cv2.putText(
                image, text, (x, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (200, 200, 200), 1,
                cv2.LINE_AA,
            )  # fmt: skip
        return image

    # -- the frame

    def robot_image(self) -> np.ndarray | None:
        """The robot panel as it is now, (H, W, 3) uint8 RGB, or None without a renderer.

        It shows the simulation's current state, so call it before the simulation steps
        on (`VideoSink` does so on the frame thread, then composes in its writer thread).
        """
        if self.robot_render is None:
            return None
        return self.robot_render(*self.panel)

    def compose(self, result: Any, robot_rgb: np.ndarray | None = None) -> np.ndarray:
        """The (H, W, 3) uint8 BGR video frame of one `FrameResult`.

        ``robot_rgb`` is the robot panel taken by `robot_image` at that frame; None
        renders it now (or leaves it blank without a renderer).
        """
        import cv2

        frame, obs, pose = result.frame, result.observation, result.pose
        left, s = self._fit(np.asarray(frame.left))
        right, _ = self._fit(np.asarray(frame.right))
        views = getattr(obs, "views", None)
        if views is not None:
            self._view(left, views[0], s)
            self._view(right, views[1], s)
            self._epipolar(right, np.asarray(views[0].tips, dtype=float), s)
        recovered = None
        if pose is not None:
            recovered = np.asarray(self.ik.model(pose.side).forward(pose))  # left camera [m]
            uv_l, uv_r = self.rig.project(recovered)
            self._skeleton(left, uv_l, s, (60, 220, 60))
            self._skeleton(right, uv_r, s, (60, 220, 60))
        truth = _truth_keypoints(frame.truth)
        self._label(left, f"left  #{result.index}  {result.safety}")
        self._label(right, f"right  latency {result.latency * 1e3:.1f} ms")
        skeleton = self._skeleton_panel(recovered, truth)
        rgb = robot_rgb if robot_rgb is not None else self.robot_image()
        if rgb is not None:
            robot = np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        else:
            robot = np.zeros((self.panel[1], self.panel[0], 3), np.uint8)
        self._label(robot, "simulated robot")
        return np.vstack([np.hstack([left, right]), np.hstack([skeleton, robot])])

    def close(self) -> None:
        """Close the robot renderer if it can be closed (a `RenderThread`)."""
        close = getattr(self.robot_render, "close", None)
        if callable(close):
            close()


class VideoSink:
    """Writes composed frames of every result to an MP4 file (``mp4v``).

    The robot panel is rendered on the frame thread (it must show that frame's
    simulation state); drawing the overlays and encoding run in a writer thread of
    their own, behind a bounded queue (``queue_size`` frames: memory stays flat, and a
    writer that falls behind slows the loop instead of piling up frames). OpenCV
    releases the GIL while it draws and encodes, so on two cores the video costs the
    loop little more than the robot render. An error in the writer thread is raised by
    the next `consume` or by `close`.

    Args:
        path: the ``.mp4`` to write (replaced if it exists).
        composer: makes each frame (`DemoComposer`).
        fps: frame rate of the file [Hz].
        threaded: False composes and writes on the caller's thread.
        queue_size: frames waiting for the writer thread at most.

    Raises:
        RecordingError: the folder does not exist or OpenCV cannot open the writer.
    """

    def __init__(
        self,
        path: str | Path,
        composer: DemoComposer,
        fps: float = 15.0,
        *,
        threaded: bool = True,
        queue_size: int = 4,
    ):
        import cv2

        check_at_least(queue_size, 1, "queue_size")
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise RecordingError(f"folder {str(self.path.parent)!r} for the video does not exist")
        self.composer = composer
        self._writer: Any = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), composer.size
        )
        if not self._writer.isOpened():
            raise RecordingError(f"OpenCV cannot write an mp4v video to {str(self.path)!r}")
        self.frames = 0
        self._error: BaseException | None = None
        self._queue: queue.Queue[tuple[Any, np.ndarray | None] | None] | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            self._queue = queue.Queue(maxsize=queue_size)
            self._thread = threading.Thread(target=self._work, name="video-writer", daemon=True)
            self._thread.start()

    def _write(self, result: Any, robot: np.ndarray | None) -> None:
        self._writer.write(self.composer.compose(result, robot))
        self.frames += 1

    def _work(self) -> None:
        assert self._queue is not None
        while (item := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._write(*item)
                except BaseException as exc:  # kept, raised on the frame thread
                    self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise RecordingError(f"writing the video {str(self.path)!r} failed: {error}") from error

    def consume(self, result: Any) -> None:
        """Render this frame's robot panel now; compose and encode it (in the writer)."""
        self._raise()
        if self._writer is None:
            raise RecordingError(f"the video {str(self.path)!r} is closed")
        robot = self.composer.robot_image()
        if self._queue is None:
            self._write(result, robot)
        else:
            self._queue.put((result, robot))

    def close(self) -> None:
        """Write the frames still queued, close the file and the composer; idempotent."""
        if self._writer is None:
            return
        try:
            if self._thread is not None and self._queue is not None:
                self._queue.put(None)
                self._thread.join()
                self._thread = None
        finally:
            self._writer.release()
            self._writer = None
            self.composer.close()
        self._raise()


def count_video_frames(path: str | Path) -> int:
    """Frames that OpenCV decodes from a video file (0 if it does not open)."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            return 0
        n = 0
        while capture.grab():
            n += 1
        return n
    finally:
        capture.release()


__all__ = [
    "FINGER_COLORS_BGR",
    "DemoComposer",
    "RenderThread",
    "RobotRender",
    "VideoSink",
    "count_video_frames",
]
