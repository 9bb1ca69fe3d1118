"""An MP4 video written frame by frame with a real encoder (PyAV's FFmpeg, H.264 by default).

Used by the dataset exports: one stream of constant frame rate whose frame ``k`` is shown
at ``k / fps`` seconds, so a reader seeking by timestamp finds each frame exactly.
PyAV (``av``) is an optional dependency: the ``[datasets]`` extra.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import ConfigError, RecordingError, check_at_least

VideoCodec = Literal["h264", "libsvtav1", "mpeg4"]
VIDEO_CODECS: tuple[str, ...] = ("h264", "libsvtav1", "mpeg4")


def require_av() -> Any:
    """The ``av`` module, or a `RecordingError` naming the extra that installs it."""
    try:
        import av
    except ImportError:
        raise RecordingError(
            "writing videos needs PyAV (`av`), which is not installed; install the datasets "
            "extra: pip install 'handbridge[datasets]'"
        ) from None
    return av


@dataclass(frozen=True)
class VideoConfig:
    """How camera streams are encoded."""

    codec: VideoCodec = "h264"
    """Encoder: "h264" (libx264, decoded everywhere), "libsvtav1" (AV1, LeRobot's own
    default, smaller files) or "mpeg4"."""
    crf: int = 18
    """Constant rate factor (h264/AV1): lower is closer to the source; 18 is visually
    lossless for H.264."""
    gop: int = 2
    """Frames between key frames (LeRobot's default 2: any frame decodes after at most one
    other, for random access while training)."""
    pix_fmt: str = "yuv420p"
    """Pixel format of the stream (yuv420p plays in every player)."""
    threads: int = 1
    """Encoder threads (1: one core per video; batch work runs videos side by side)."""

    def __post_init__(self) -> None:
        if self.codec not in VIDEO_CODECS:
            raise ConfigError(f"video codec {self.codec!r} unknown; valid: {VIDEO_CODECS}")
        if not 0 <= self.crf <= 51:
            raise ConfigError(f"crf must be in 0..51, got {self.crf!r}")
        check_at_least(self.gop, 1, "gop", "frame")
        check_at_least(self.threads, 1, "threads")


class Mp4Writer(Closeable):
    """Writes (H, W, 3) uint8 RGB frames to an MP4 at ``fps``; frame k is at k / fps [s].

    Args:
        path: the ``.mp4`` to create (its folder must exist).
        width, height: frame size [px], even numbers (4:2:0 chroma).
        fps: frames per second [1/s].
        config: codec settings.

    Raises:
        RecordingError: PyAV missing, an odd frame size, or a frame of another size.
    """

    def __init__(
        self, path: str | Path, width: int, height: int, fps: int, config: VideoConfig
    ) -> None:
        av = require_av()
        if width % 2 or height % 2 or width <= 0 or height <= 0:
            raise RecordingError(f"video frames must have even sizes, got {width}x{height} px")
        self.path = Path(path)
        self.size = (width, height)
        self.frames = 0
        self._container = av.open(str(self.path), mode="w")
        options = {"g": str(config.gop)}
        if config.codec in ("h264", "libsvtav1"):
            options["crf"] = str(config.crf)
        if config.codec == "h264":
            options["threads"] = str(config.threads)
        stream = self._container.add_stream(config.codec, rate=fps, options=options)
        stream.width, stream.height = width, height
        stream.pix_fmt = config.pix_fmt
        stream.time_base = Fraction(1, fps)
        if config.codec != "h264":
            stream.thread_count = config.threads
        self._stream = stream
        self._av = av
        self._closed = False

    def write(self, rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 RGB frame."""
        array = np.ascontiguousarray(rgb, dtype=np.uint8)
        if array.shape != (self.size[1], self.size[0], 3):
            raise RecordingError(
                f"video {str(self.path)!r} is {self.size[0]}x{self.size[1]}; got a frame of "
                f"shape {array.shape}"
            )
        frame = self._av.VideoFrame.from_ndarray(array, format="rgb24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and write the file's index; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
        finally:
            self._container.close()


def video_frame_count(path: str | Path) -> int:
    """Frames in an MP4, counted by decoding it."""
    av = require_av()
    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


def stream_info(path: str | Path) -> dict[str, Any]:
    """The ``video.*`` entries LeRobot keeps for a camera feature, read from the file."""
    av = require_av()
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": int(stream.height),
            "video.width": int(stream.width),
            "video.codec": str(stream.codec_context.codec.canonical_name),
            "video.pix_fmt": str(stream.pix_fmt),
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate or stream.average_rate or 0),
            "video.channels": 3,
            "has_audio": bool(container.streams.audio),
        }


__all__ = [
    "VIDEO_CODECS",
    "Mp4Writer",
    "VideoCodec",
    "VideoConfig",
    "require_av",
    "stream_info",
    "video_frame_count",
]
