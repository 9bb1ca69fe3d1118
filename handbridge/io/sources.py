"""Frame sources: everything that yields `StereoFrame`s into the pipeline.

Every source is an iterable of `StereoFrame` (left/right (H, W, 3) uint8 BGR, per-camera
times [s], 0-based index) that holds at most one pair in memory, and a context manager
that releases its files or devices. Sources check what they can before the first frame
(missing or unreadable files, mismatched sizes or lengths) and raise `SourceError` naming
the bad input; a problem found mid-run (a video ending early, a camera unplugged) ends
the iteration after every good pair already delivered, so nothing captured is lost.

- `ImageFolderSource`: image pairs on disk (two folders, ``left/`` + ``right/``
  subfolders, or ``left*.png`` / ``right*.png`` files in one folder).
- `VideoSource`: two synchronised video files, or one side-by-side video.
- `CameraSource`: two live `cv2.VideoCapture` cameras, paired by timestamp: frames of
  the earlier camera are dropped until a pair lies within a threshold.
- `RecordingSource`: the camera images of a capture (`handbridge.io.capture`).

The synthetic renderer's source is `handbridge.render.SyntheticSource`.
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import ConfigError, SourceError, check_at_least, choices
from handbridge.stereo.frame import StereoFrame

log = logging.getLogger(__name__)

IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
"""Image file types `ImageFolderSource` reads (case-insensitive)."""

VideoLayout = Literal["pair", "side_by_side"]
TimestampMode = Literal["auto", "host", "device"]


@runtime_checkable
class FrameSource(Protocol):
    """What the pipeline needs from a source: an iterable of frames that can be closed."""

    def __iter__(self) -> Iterator[StereoFrame]:
        """Yield frames in order; may be called once."""
        ...

    def close(self) -> None:
        """Release files and devices; idempotent."""
        ...


class _SourceBase(Closeable):
    """Context-manager plumbing and the end-of-stream reason shared by all sources."""

    end_reason: str | None
    """Why iteration stopped early (``None`` while running or after a normal end)."""

    def __init__(self) -> None:
        self.end_reason = None
        self._closed = False

    def close(self) -> None:
        """Release files and devices; idempotent."""
        self._closed = True

    def _stop(self, reason: str) -> None:
        self.end_reason = reason
        log.warning("%s stopped: %s", type(self).__name__, reason)


def _natural_key(name: str) -> list[Any]:
    """Sort key putting ``frame2`` before ``frame10``."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


def _read_image(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise SourceError(f"cannot read image {str(path)!r} (missing, unreadable or not an image)")
    return np.ascontiguousarray(image, dtype=np.uint8)


def _check_fps(fps: float) -> float:
    if not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps must be a positive number [Hz], got {fps!r}")
    return float(fps)


# --------------------------------------------------------------------------- folders


@dataclass(frozen=True)
class ImagePair:
    """One left/right pair of image files found by `ImageFolderSource`."""

    left: Path
    right: Path


class ImageFolderSource(_SourceBase):
    """Stereo pairs from image files.

    Layouts (chosen by what is on disk):
      - ``ImageFolderSource(left_dir, right_dir)``: two folders, paired by sorted
        (natural) order; both must hold the same number of images.
      - ``ImageFolderSource(root)`` with ``root/left/`` and ``root/right/``: paired by
        identical file names.
      - ``ImageFolderSource(root)`` with ``left<key>.<ext>`` and ``right<key>.<ext>``
        files (e.g. ``left01.jpg``, ``right01.jpg``): paired by ``<key>``.

    Only files directly inside the folders are read, and an entry whose real path lies
    outside its folder (a symlink pointing elsewhere) is refused.

    Args:
        left: the root folder, or the left folder when ``right`` is given.
        right: the right folder, or ``None``.
        fps: frame rate used for timestamps, ``t = index / fps`` [s].

    Raises:
        SourceError: missing folders, no images, unpaired names or different counts.
        Image sizes are checked on the first pair and every pair after it.
    """

    def __init__(self, left: str | Path, right: str | Path | None = None, fps: float = 15.0):
        super().__init__()
        self.fps = _check_fps(fps)
        self.pairs: tuple[ImagePair, ...] = self._find_pairs(Path(left), right)
        first_left = _read_image(self.pairs[0].left)
        first_right = _read_image(self.pairs[0].right)
        if first_left.shape != first_right.shape:
            raise SourceError(
                f"left and right images differ in size: {self.pairs[0].left.name} is "
                f"{_wh(first_left)}, {self.pairs[0].right.name} is {_wh(first_right)}"
            )
        self.size: tuple[int, int] = (first_left.shape[1], first_left.shape[0])
        """(width, height) [px] of every image."""

    def __len__(self) -> int:
        return len(self.pairs)

    @staticmethod
    def _images_in(folder: Path) -> list[Path]:
        if not folder.is_dir():
            raise SourceError(f"image folder {str(folder)!r} does not exist or is not a folder")
        root = folder.resolve()
        found: list[Path] = []
        for entry in folder.iterdir():
            if entry.suffix.lower() not in IMAGE_SUFFIXES or not entry.is_file():
                continue
            if entry.resolve().parent != root:
                raise SourceError(
                    f"image {str(entry)!r} points outside its folder {str(folder)!r}; refused"
                )
            found.append(entry)
        return sorted(found, key=lambda p: _natural_key(p.name))

    def _find_pairs(self, left: Path, right: str | Path | None) -> tuple[ImagePair, ...]:
        if right is not None:
            lefts, rights = self._images_in(left), self._images_in(Path(right))
            if not lefts or not rights:
                empty = left if not lefts else Path(right)
                raise SourceError(
                    f"no images ({', '.join(IMAGE_SUFFIXES)}) in folder {str(empty)!r}"
                )
            if len(lefts) != len(rights):
                raise SourceError(
                    f"left folder {str(left)!r} holds {len(lefts)} images but right folder "
                    f"{str(right)!r} holds {len(rights)}; they must pair one to one"
                )
            return tuple(ImagePair(a, b) for a, b in zip(lefts, rights, strict=True))
        if not left.is_dir():
            raise SourceError(f"image folder {str(left)!r} does not exist or is not a folder")
        if (left / "left").is_dir() or (left / "right").is_dir():
            lefts, rights = self._images_in(left / "left"), self._images_in(left / "right")
            return self._pair_by_key({p.name: p for p in lefts}, {p.name: p for p in rights}, left)
        images = self._images_in(left)
        by_side: dict[str, dict[str, Path]] = {"left": {}, "right": {}}
        for path in images:
            name = path.name.lower()
            for side in by_side:
                if name.startswith(side):
                    by_side[side][path.name[len(side) :]] = path
        return self._pair_by_key(by_side["left"], by_side["right"], left)

    @staticmethod
    def _pair_by_key(
        lefts: dict[str, Path], rights: dict[str, Path], root: Path
    ) -> tuple[ImagePair, ...]:
        if not lefts and not rights:
            raise SourceError(
                f"no stereo images in {str(root)!r}: want left/ and right/ subfolders or "
                f"left*.png / right*.png files ({', '.join(IMAGE_SUFFIXES)})"
            )
        unpaired = sorted(set(lefts) ^ set(rights), key=_natural_key)
        if unpaired:
            raise SourceError(
                f"{len(unpaired)} images in {str(root)!r} have no partner on the other "
                f"side, e.g. {', '.join(repr(u) for u in unpaired[:3])}"
            )
        keys = sorted(lefts, key=_natural_key)
        return tuple(ImagePair(lefts[k], rights[k]) for k in keys)

    def __iter__(self) -> Iterator[StereoFrame]:
        width, height = self.size
        for index, pair in enumerate(self.pairs):
            if self._closed:
                return
            left, right = _read_image(pair.left), _read_image(pair.right)
            for path, image in ((pair.left, left), (pair.right, right)):
                if (image.shape[1], image.shape[0]) != (width, height):
                    raise SourceError(
                        f"image {str(path)!r} is {_wh(image)}, the others are {width}x{height}"
                    )
            t = index / self.fps
            yield StereoFrame(left, right, t, t, index)


def _wh(image: np.ndarray) -> str:
    return f"{image.shape[1]}x{image.shape[0]}"


# --------------------------------------------------------------------------- videos


class VideoSource(_SourceBase):
    """Stereo pairs from video files: two synchronised files, or one side-by-side file.

    Args:
        left: the left video, or the side-by-side video when ``right`` is ``None``.
        right: the right video (layout "pair"), or ``None`` (layout "side_by_side": the
            left half of each frame is the left camera, the right half the right one).
        fps: frame rate for timestamps [Hz]; ``None`` takes the file's (30 if it has none).
            Timestamps are ``index / fps`` [s], identical for both cameras.

    Raises:
        SourceError: a file that is missing or cannot be decoded, two videos of different
            frame sizes or frame counts, an odd side-by-side width. If one video ends before
            the other anyway (counts in headers can be wrong), iteration stops after the
            last complete pair and `end_reason` says why.
    """

    def __init__(self, left: str | Path, right: str | Path | None = None, fps: float | None = None):
        super().__init__()
        import cv2

        self.layout: VideoLayout = "side_by_side" if right is None else "pair"
        self.paths: list[Path] = [Path(left)] if right is None else [Path(left), Path(right)]
        self._captures: list[Any] = []
        try:
            for path in self.paths:
                self._captures.append(_open_video(path))
            sizes = [
                (int(c.get(cv2.CAP_PROP_FRAME_WIDTH)), int(c.get(cv2.CAP_PROP_FRAME_HEIGHT)))
                for c in self._captures
            ]
            counts = [int(c.get(cv2.CAP_PROP_FRAME_COUNT)) for c in self._captures]
            if self.layout == "pair":
                if sizes[0] != sizes[1]:
                    raise SourceError(
                        f"videos differ in frame size: {str(self.paths[0])!r} is "
                        f"{sizes[0][0]}x{sizes[0][1]}, {str(self.paths[1])!r} is "
                        f"{sizes[1][0]}x{sizes[1][1]}"
                    )
                if counts[0] > 0 and counts[1] > 0 and counts[0] != counts[1]:
                    raise SourceError(
                        f"videos differ in length: {str(self.paths[0])!r} has {counts[0]} "
                        f"frames, {str(self.paths[1])!r} has {counts[1]}; stereo videos must "
                        "be synchronised frame by frame"
                    )
                self.size: tuple[int, int] = sizes[0]
                """(width, height) [px] of each camera's image."""
            else:
                if sizes[0][0] % 2:
                    raise SourceError(
                        f"side-by-side video {str(self.paths[0])!r} is {sizes[0][0]} px wide; "
                        "an even width is needed to split it into left and right halves"
                    )
                self.size = (sizes[0][0] // 2, sizes[0][1])
            self.frame_count: int = max(0, min(counts))
            """Frames announced by the file header (0 if unknown)."""
            file_fps = float(self._captures[0].get(cv2.CAP_PROP_FPS) or 0.0)
            self.fps = _check_fps(fps) if fps is not None else (file_fps if file_fps > 0 else 30.0)
        except BaseException:
            self.close()
            raise

    def __len__(self) -> int:
        return self.frame_count

    def close(self) -> None:
        """Release the video files; idempotent."""
        for capture in self._captures:
            capture.release()
        self._captures = []
        super().close()

    def __iter__(self) -> Iterator[StereoFrame]:
        index = 0
        while not self._closed and self._captures:
            images: list[Any] = []
            for capture in self._captures:
                ok, image = capture.read()
                images.append(image if ok else None)
            if any(image is None for image in images):
                if self.layout == "pair" and any(image is not None for image in images):
                    ended = self.paths[[image is None for image in images].index(True)]
                    self._stop(
                        f"video {str(ended)!r} ended after {index} frames while the other "
                        "goes on; the videos differ in length"
                    )
                elif index == 0:
                    raise SourceError(f"video {str(self.paths[0])!r} holds no readable frame")
                return
            if self.layout == "pair":
                left, right = images
            else:
                half = self.size[0]
                left = np.ascontiguousarray(images[0][:, :half])
                right = np.ascontiguousarray(images[0][:, half:])
            t = index / self.fps
            yield StereoFrame(left, right, t, t, index)
            index += 1


def _open_video(path: Path) -> Any:
    import cv2

    if not path.is_file():
        raise SourceError(f"video {str(path)!r} does not exist")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        capture.release()
        raise SourceError(
            f"cannot open video {str(path)!r} (unreadable or not a video OpenCV decodes)"
        )
    return capture


# --------------------------------------------------------------------------- cameras


class CaptureLike(Protocol):
    """The part of `cv2.VideoCapture` a `CameraSource` uses (a fake camera provides it)."""

    def isOpened(self) -> bool: ...

    def grab(self) -> bool: ...

    def retrieve(self) -> tuple[bool, Any]: ...

    def get(self, prop: int) -> float: ...

    def set(self, prop: int, value: float) -> bool: ...

    def release(self) -> None: ...


CaptureFactory = Callable[[int | str], CaptureLike]


@dataclass(frozen=True)
class CameraSyncStats:
    """How pairing went in a `CameraSource` so far."""

    pairs: int
    """Pairs delivered."""
    dropped_left: int
    """Left frames dropped because the left camera was behind."""
    dropped_right: int
    """Right frames dropped because the right camera was behind."""
    max_skew: float
    """Largest |t_right - t_left| of a delivered pair [s]."""


class CameraSource(_SourceBase):
    """Two live cameras paired by timestamp.

    Each step grabs one frame from each camera. While the two capture times differ by
    more than ``sync_threshold``, the camera whose frame is earlier grabs again (its old
    frame is dropped), as the thesis had to with unsynchronised FireWire cameras; only
    then are both images decoded. After ``max_drops`` drops in a row the cameras are
    taken to be unsynchronisable and `SourceError` is raised.

    A camera that stops delivering (unplugged, ``grab()`` or ``retrieve()`` fails) ends
    the iteration cleanly after the last complete pair; `end_reason` names the camera.

    Args:
        left: left device index or URL/path as `cv2.VideoCapture` takes it.
        right: right device.
        sync_threshold: largest accepted |t_right - t_left| [s].
        max_drops: drops in a row before giving up.
        width, height: requested capture size [px] (``None`` keeps the camera's).
        timestamps: "device": the capture's own ``CAP_PROP_POS_MSEC`` (on V4L2 the
            driver's buffer time, taken when the frame was captured); "host": the
            monotonic clock when ``grab()`` returned (only as good as the grabs are
            prompt); "auto" (default): "device" if both cameras report a positive time
            on their first grab, else "host".
        capture_factory: makes a capture from a device (default `cv2.VideoCapture`);
            tests and ``--fake-camera`` pass a fake.
        clock: the host clock [s] (default `time.monotonic`).
        max_frames: stop after this many pairs (``None``: until a camera stops).
        buffer_size: frames the driver may queue per camera (``CAP_PROP_BUFFERSIZE``);
            1 keeps frames fresh when the loop runs slower than the cameras (ignored by
            backends that do not support it).

    Raises:
        SourceError: a camera that cannot be opened, cameras of different sizes.
    """

    def __init__(
        self,
        left: int | str = 0,
        right: int | str = 1,
        *,
        sync_threshold: float = 0.010,
        max_drops: int = 30,
        width: int | None = None,
        height: int | None = None,
        timestamps: TimestampMode = "auto",
        capture_factory: CaptureFactory | None = None,
        clock: Callable[[], float] = time.monotonic,
        max_frames: int | None = None,
        buffer_size: int | None = 1,
    ):
        super().__init__()
        import cv2

        if not (math.isfinite(sync_threshold) and sync_threshold > 0):
            raise ConfigError(f"sync_threshold must be a positive time [s], got {sync_threshold!r}")
        check_at_least(max_drops, 0, "max_drops")
        modes = ("auto", "host", "device")
        if timestamps not in modes:
            raise ConfigError(f"timestamps {timestamps!r} unknown; valid: {choices(modes)}")
        self.sync_threshold = float(sync_threshold)
        self.max_drops = int(max_drops)
        self.timestamps: TimestampMode = timestamps
        self.max_frames = max_frames
        self._clock = clock
        factory: Any = capture_factory or cv2.VideoCapture
        self.devices = (left, right)
        self._captures: list[CaptureLike] = []
        self._dropped = [0, 0]
        self._auto: list[float | None] = [None, None]
        self._pairs = 0
        self._max_skew = 0.0
        try:
            for side, device in zip(("left", "right"), self.devices, strict=True):
                capture = factory(device)
                if not capture.isOpened():
                    capture.release()
                    raise SourceError(
                        f"cannot open the {side} camera {device!r} (not connected, busy, "
                        "or no permission; on Linux see ls /dev/video*)"
                    )
                if width is not None:
                    capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
                if height is not None:
                    capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
                if buffer_size is not None:
                    capture.set(cv2.CAP_PROP_BUFFERSIZE, buffer_size)
                self._captures.append(capture)
            sizes = [
                (int(c.get(cv2.CAP_PROP_FRAME_WIDTH)), int(c.get(cv2.CAP_PROP_FRAME_HEIGHT)))
                for c in self._captures
            ]
            if sizes[0] != sizes[1]:
                raise SourceError(
                    f"cameras deliver different sizes: left {sizes[0][0]}x{sizes[0][1]}, "
                    f"right {sizes[1][0]}x{sizes[1][1]}; request one size with width/height"
                )
            self.size: tuple[int, int] = sizes[0]
        except BaseException:
            self.close()
            raise

    @property
    def stats(self) -> CameraSyncStats:
        """Pairing statistics so far."""
        return CameraSyncStats(self._pairs, self._dropped[0], self._dropped[1], self._max_skew)

    def close(self) -> None:
        """Release both cameras; idempotent."""
        for capture in self._captures:
            capture.release()
        self._captures = []
        super().close()

    def _grab(self, i: int) -> float | None:
        import cv2

        if not self._captures[i].grab():
            return None
        host = float(self._clock())
        if self.timestamps == "host":
            return host
        device = float(self._captures[i].get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
        if self.timestamps == "auto":
            self._auto[i] = device
            return host
        return device

    def _resolve_auto(self, times: list[float | None]) -> list[float | None]:
        """Decide "auto" on the first pair: device times if both cameras report them."""
        device = all(t is not None and t > 0 for t in self._auto)
        self.timestamps = "device" if device else "host"
        log.info("camera timestamps: %s", self.timestamps)
        return list(self._auto) if device else times

    def __iter__(self) -> Iterator[StereoFrame]:
        names = ("left", "right")
        while not self._closed and self._captures:
            if self.max_frames is not None and self._pairs >= self.max_frames:
                return
            times = [self._grab(0), self._grab(1)]
            if self.timestamps == "auto" and None not in times:
                times = self._resolve_auto(times)
            drops = 0
            while True:
                lost = [i for i in (0, 1) if times[i] is None]
                if lost:
                    self._stop(
                        f"the {names[lost[0]]} camera {self.devices[lost[0]]!r} stopped "
                        f"delivering frames (disconnected?) after {self._pairs} pairs"
                    )
                    return
                t_left, t_right = float(times[0]), float(times[1])  # type: ignore[arg-type]
                if abs(t_right - t_left) <= self.sync_threshold:
                    break
                if drops >= self.max_drops:
                    raise SourceError(
                        f"cameras cannot be synchronised: after {drops} dropped frames the "
                        f"capture times still differ by {abs(t_right - t_left) * 1e3:.1f} ms "
                        f"(threshold {self.sync_threshold * 1e3:.1f} ms); raise sync_threshold "
                        "or check the frame rates"
                    )
                behind = 0 if t_left < t_right else 1
                self._dropped[behind] += 1
                drops += 1
                times[behind] = self._grab(behind)
            images = []
            for i in (0, 1):
                ok, image = self._captures[i].retrieve()
                if not ok or image is None:
                    self._stop(
                        f"the {names[i]} camera {self.devices[i]!r} failed to decode a frame "
                        f"(disconnected?) after {self._pairs} pairs"
                    )
                    return
                images.append(np.ascontiguousarray(image, dtype=np.uint8))
            index = self._pairs
            self._pairs += 1
            self._max_skew = max(self._max_skew, abs(t_right - t_left))
            yield StereoFrame(images[0], images[1], t_left, t_right, index)


class FakeCapture:
    """A stand-in for `cv2.VideoCapture` that replays images at given capture times.

    Used by tests and by ``handbridge teleop --fake-camera``: it lets the camera pairing
    and the disconnect handling run without hardware.

    Args:
        images: images to deliver, cycled; (H, W, 3) uint8 each.
        times: capture time of each grab [s] (``CAP_PROP_POS_MSEC`` reports it); length
            = the number of grabs before the camera "disconnects".
        clock_setter: called with the time of each grab, so a fake host clock can follow.
    """

    def __init__(
        self,
        images: Sequence[np.ndarray],
        times: Sequence[float],
        clock_setter: Callable[[float], None] | None = None,
    ):
        if not images:
            raise SourceError("a FakeCapture needs at least one image")
        self._images = list(images)
        self._times = np.asarray(times, dtype=float)
        self._next = 0
        self._current: int | None = None
        self._opened = True
        self._clock_setter = clock_setter

    def isOpened(self) -> bool:
        return self._opened

    def grab(self) -> bool:
        if not self._opened or self._next >= len(self._times):
            return False
        self._current = self._next
        self._next += 1
        if self._clock_setter is not None:
            self._clock_setter(float(self._times[self._current]))
        return True

    def retrieve(self) -> tuple[bool, Any]:
        if self._current is None:
            return False, None
        return True, self._images[self._current % len(self._images)].copy()

    def get(self, prop: int) -> float:
        import cv2

        h, w = self._images[0].shape[:2]
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(w)
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(h)
        if prop == cv2.CAP_PROP_POS_MSEC and self._current is not None:
            return float(self._times[self._current]) * 1e3
        return 0.0

    def set(self, prop: int, value: float) -> bool:
        return False

    def release(self) -> None:
        self._opened = False


class PlaybackCameras:
    """Two stand-in cameras playing stereo frames like two free-running cameras.

    For ``handbridge teleop --fake-camera``, the examples and tests: hand
    ``capture_factory=cams.capture`` and ``timestamps="device"`` to a `CameraSource`.
    Each left grab takes the next frame; the right camera first delivers one stale frame
    (one period early) and then lags the left by ``lag`` [s], so the pairing has to drop
    a frame; when the frames run out both cameras "disconnect" (grab fails).

    Args:
        frames: iterable of `StereoFrame`s (consumed lazily: one frame in memory).
        fps: frame rate [Hz] (sets the stale frame's time).
        size: (width, height) [px] the cameras report.
        lag: right camera delay [s].
    """

    def __init__(
        self,
        frames: Iterable[StereoFrame],
        fps: float,
        size: tuple[int, int],
        lag: float = 0.003,
    ):
        self._source = frames
        self._frames = iter(frames)
        self.current: StereoFrame | None = None
        self.fps = _check_fps(fps)
        self.size = (int(size[0]), int(size[1]))
        self.lag = float(lag)

    def capture(self, device: int | str) -> CaptureLike:
        """The capture of device 0 (left) or anything else (right)."""
        return _PlaybackCapture(self, 0 if str(device) == "0" else 1)

    def _next(self) -> StereoFrame | None:
        self.current = next(self._frames, None)
        return self.current

    def close(self) -> None:
        """Close the frame source if it can be closed (called when the left is released)."""
        close = getattr(self._source, "close", None)
        if callable(close):
            close()


class _PlaybackCapture:
    def __init__(self, cameras: PlaybackCameras, side: int):
        self.cameras, self.side = cameras, side
        self.stale = side == 1
        self.image: np.ndarray | None = None
        self.t = 0.0
        self.opened = True

    def isOpened(self) -> bool:
        return self.opened

    def grab(self) -> bool:
        cams = self.cameras
        frame = cams._next() if self.side == 0 else cams.current
        if frame is None or not self.opened:
            return False
        if self.side == 0:
            self.image, self.t = frame.left, frame.t_left
        elif self.stale:
            self.stale = False
            self.image, self.t = frame.right, frame.t_right - 1.0 / cams.fps
        else:
            self.image, self.t = frame.right, frame.t_right + cams.lag
        return True

    def retrieve(self) -> tuple[bool, Any]:
        if self.image is None:
            return False, None
        return True, self.image.copy()

    def get(self, prop: int) -> float:
        import cv2

        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(self.cameras.size[0])
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(self.cameras.size[1])
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.t * 1e3
        return 0.0

    def set(self, prop: int, value: float) -> bool:
        return False

    def release(self) -> None:
        if self.opened and self.side == 0:
            self.cameras.close()
        self.opened = False


# --------------------------------------------------------------------------- recordings


class RecordingSource(_SourceBase):
    """The camera images of a capture file (`handbridge.io.capture`) as `StereoFrame`s.

    Frames carry the recorded per-camera times [s] and indices. A truncated capture
    yields every frame up to its last complete chunk (the reader warns how much was lost).

    Args:
        path: the ``.mcap`` capture.

    Raises:
        RecordingError: the file is missing, not a capture, or holds no camera images.
    """

    def __init__(self, path: str | Path):
        super().__init__()
        from handbridge.io.capture import CaptureReader

        self.path = Path(path)
        self._reader = CaptureReader(self.path)
        if self._reader.summary.image_pairs == 0:
            self._reader.close()
            from handbridge.errors import RecordingError

            raise RecordingError(
                f"capture {str(self.path)!r} holds no camera images (recorded with images off?)"
            )
        self.size: tuple[int, int] | None = None

    def __len__(self) -> int:
        return self._reader.summary.image_pairs

    def close(self) -> None:
        """Close the capture file; idempotent."""
        self._reader.close()
        super().close()

    def __iter__(self) -> Iterator[StereoFrame]:
        for frame in self._reader.frames():
            if self._closed:
                return
            yield frame
        if self._reader.truncated:
            self.end_reason = self._reader.truncated


# --------------------------------------------------------------------------- opening


SOURCE_KINDS: tuple[str, ...] = ("video", "folder", "recording", "camera")
"""Kinds `open_source` tells apart."""


def open_source(inputs: Sequence[str | Path], *, fps: float | None = None) -> FrameSource:
    """The source for command-line inputs.

    - one ``.mcap`` file: `RecordingSource`;
    - one video file: side-by-side `VideoSource`; two video files: a pair;
    - one folder (``left/``+``right/`` or ``left*``/``right*`` images) or two folders:
      `ImageFolderSource`;
    - ``camera:L,R`` (device indices, e.g. ``camera:0,1``): `CameraSource`.

    Raises:
        SourceError: inputs that are none of these (says what was expected).
    """
    items = [str(i) for i in inputs]
    if len(items) == 1 and items[0].startswith("camera:"):
        try:
            left, right = (int(d) for d in items[0][len("camera:") :].split(","))
        except ValueError:
            raise SourceError(
                f"camera input {items[0]!r} must be camera:LEFT,RIGHT with device indices, "
                "e.g. camera:0,1"
            ) from None
        return CameraSource(left, right)
    if not 1 <= len(items) <= 2:
        raise SourceError(
            f"give one or two inputs (video files, image folders, a capture or camera:L,R), "
            f"got {len(items)}"
        )
    paths = [Path(i) for i in items]
    for path in paths:
        if not path.exists():
            raise SourceError(f"input {str(path)!r} does not exist")
    if all(p.is_dir() for p in paths):
        return ImageFolderSource(paths[0], paths[1] if len(paths) == 2 else None, fps=fps or 15.0)
    if any(p.is_dir() for p in paths):
        raise SourceError(
            f"inputs {', '.join(map(repr, items))} mix a folder and a file; give two videos "
            "or two folders"
        )
    if len(paths) == 1 and paths[0].suffix.lower() == ".mcap":
        return RecordingSource(paths[0])
    return VideoSource(paths[0], paths[1] if len(paths) == 2 else None, fps=fps)


def paced(frames: Iterable[StereoFrame], fps: float) -> Iterator[StereoFrame]:
    """``frames`` no faster than ``fps`` [Hz] (a live source's pace, for a recorded one)."""
    period = 1.0 / fps
    next_time = time.perf_counter()
    for frame in frames:
        delay = next_time - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        next_time += period
        yield frame


__all__ = [
    "IMAGE_SUFFIXES",
    "SOURCE_KINDS",
    "CameraSource",
    "CameraSyncStats",
    "CaptureLike",
    "FakeCapture",
    "FrameSource",
    "ImageFolderSource",
    "ImagePair",
    "PlaybackCameras",
    "RecordingSource",
    "VideoSource",
    "open_source",
    "paced",
]
