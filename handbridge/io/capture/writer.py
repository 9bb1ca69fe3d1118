"""Writing a capture: `CaptureWriter` puts frames and values into an MCAP file, in chunks.

Messages are grouped into chunks (CRC-checked, compressed) that go straight to the
operating system when they close, so a killed capture keeps every closed chunk (see
`handbridge.io.capture`).
"""

from __future__ import annotations

import base64
import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import ConfigError, RecordingError, check_at_least, choices
from handbridge.io.capture.images import IMAGE_FORMATS, ImageFormat, encode_image
from handbridge.io.capture.schema import (
    CAPTURE_FORMAT,
    CAPTURE_VERSION,
    IMAGE_SCHEMA,
    TOPIC_LEFT_IMAGE,
    TOPIC_RIGHT_IMAGE,
    schema_for_record,
)
from handbridge.stereo.frame import StereoFrame

Compression = Literal["zstd", "lz4", "none"]
COMPRESSIONS: tuple[str, ...] = ("zstd", "lz4", "none")


class _DirectStream:
    """A write-through file for the MCAP writer: every write reaches the OS at once.

    `mcap.writer.Writer` writes a whole chunk (or a small record) per ``write``; with no
    user-space buffer in between, a killed process loses only the chunk in progress.
    """

    def __init__(self, path: Path, fsync: bool):
        self._file: BinaryIO = open(path, "wb", buffering=0)  # noqa: SIM115 (closed in close)
        self._position = 0
        self._fsync = fsync

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            if n is None:  # pragma: no cover (non-blocking files only)
                continue
            view = view[n:]
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


@dataclass(frozen=True)
class CaptureConfig:
    """How a capture is written."""

    image_format: ImageFormat = "zstd"
    """Camera image encoding, one of `IMAGE_FORMATS` (lossless "zstd" by default)."""
    jpeg_quality: int = 90
    """JPEG quality, 1..100."""
    chunk_size: int = 1 << 20
    """A chunk closes when it holds this many bytes [bytes]."""
    flush_interval: float = 0.5
    """... or when this much time has passed since the last chunk closed [s]."""
    compression: Compression = "zstd"
    """Chunk compression: "zstd", "lz4" or "none"."""
    fsync: bool = False
    """fsync after each closed chunk (survives power loss, not only a killed process)."""
    images: bool = True
    """Record camera images at all."""
    foxglove: bool = True
    """Also write Foxglove-schema channels (`handbridge.io.foxglove`): images, camera
    calibration, transforms, the hand and robot fingertips as a 3D scene."""

    def __post_init__(self) -> None:
        if self.image_format not in IMAGE_FORMATS:
            raise ConfigError(
                f"image_format {self.image_format!r} unknown; valid: {choices(IMAGE_FORMATS)}"
            )
        if self.compression not in COMPRESSIONS:
            raise ConfigError(
                f"compression {self.compression!r} unknown; valid: {choices(COMPRESSIONS)}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality!r}")
        check_at_least(self.chunk_size, 1024, "chunk_size", "bytes")
        if not (math.isfinite(self.flush_interval) and self.flush_interval > 0):
            raise ConfigError(f"flush_interval must be > 0 [s], got {self.flush_interval!r}")


def _time_ns(t: float, what: str) -> int:
    if not (math.isfinite(t) and t >= 0):
        raise RecordingError(f"{what} time must be a finite time >= 0 [s], got {t!r}")
    return round(t * 1e9)


class CaptureWriter(Closeable):
    """Writes a capture file (see the module docstring for its layout).

    Args:
        path: the ``.mcap`` file to create.
        metadata: strings stored in the file's ``handbridge`` metadata record (robot name,
            side, rig, source...); values that are not strings are stored as JSON.
        config: chunking, compression and image settings.
        overwrite: replace an existing file (refused otherwise, to lose nothing).
        clock: host clock for ``publish_time`` and the flush interval [s].

    Raises:
        RecordingError: the file exists (without ``overwrite``) or cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Any] | None = None,
        config: CaptureConfig | None = None,
        *,
        overwrite: bool = False,
        clock: Callable[[], float] = time.time,
    ):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.config = config or CaptureConfig()
        self._clock = clock
        if self.path.exists() and not overwrite:
            raise RecordingError(
                f"capture {str(self.path)!r} already exists; choose another name or overwrite"
            )
        if not self.path.parent.is_dir():
            raise RecordingError(f"folder {str(self.path.parent)!r} for the capture does not exist")
        try:
            self._stream = _DirectStream(self.path, self.config.fsync)
        except OSError as exc:
            raise RecordingError(f"cannot create capture {str(self.path)!r}: {exc}") from None
        compression = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[self.config.compression]
        self._writer = Writer(
            self._stream,  # type: ignore[arg-type]
            chunk_size=self.config.chunk_size,
            compression=compression,
        )
        self._writer.start(profile="", library=f"handbridge {CAPTURE_FORMAT}/{CAPTURE_VERSION}")
        info = {"format": CAPTURE_FORMAT, "version": str(CAPTURE_VERSION)}
        for key, value in (metadata or {}).items():
            info[str(key)] = value if isinstance(value, str) else json.dumps(value)
        self.metadata: dict[str, str] = info
        self._writer.add_metadata("handbridge", info)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, dict[str, Any]] = {}
        self.counts: Counter[str] = Counter()
        """Messages written per topic."""
        self._last_flush = self._clock()
        self._closed = False
        self._stream.flush()
        self._foxglove: Any = None
        if self.config.foxglove:
            from handbridge.io.foxglove import FoxgloveChannels

            self._foxglove = FoxgloveChannels(info, self.config.jpeg_quality)

    # -- channels

    def _channel(self, topic: str, sample: Mapping[str, Any]) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            from handbridge.io.foxglove import FOXGLOVE_TOPICS, foxglove_schema

            if topic in FOXGLOVE_TOPICS:
                schema = foxglove_schema(FOXGLOVE_TOPICS[topic])
            elif topic in (TOPIC_LEFT_IMAGE, TOPIC_RIGHT_IMAGE):
                schema = IMAGE_SCHEMA
            else:
                schema = schema_for_record(f"handbridge{topic.replace('/', '.')}", sample)
            schema_id = self._writer.register_schema(
                name=str(schema["title"]),
                encoding="jsonschema",
                data=json.dumps(schema).encode(),
            )
            channel = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
            self._channels[topic] = channel
            self._schemas[topic] = schema
        return channel

    # -- writing

    def write_record(self, topic: str, record: Mapping[str, Any], t: float, index: int) -> None:
        """Write one JSON record on ``topic`` at time ``t`` [s] for frame ``index``."""
        if self._closed:
            raise RecordingError(f"capture {str(self.path)!r} is closed; cannot write {topic}")
        if not topic.startswith("/"):
            raise RecordingError(f"topic {topic!r} must start with '/'")
        try:
            data = json.dumps(record, allow_nan=True, separators=(",", ":")).encode()
        except (TypeError, ValueError) as exc:
            raise RecordingError(f"record for {topic} is not JSON-able: {exc}") from None
        channel = self._channel(topic, record)
        self._writer.add_message(
            channel_id=channel,
            log_time=_time_ns(t, topic),
            data=data,
            publish_time=_time_ns(max(self._clock(), 0.0), "host"),
            sequence=int(index),
        )
        self.counts[topic] += 1
        if self._clock() - self._last_flush >= self.config.flush_interval:
            self.flush()

    def write_value(self, topic: str, value: Any, t: float, index: int) -> None:
        """Write a value type through its ``to_record()``."""
        to_record = getattr(value, "to_record", None)
        if to_record is None:
            raise RecordingError(
                f"{type(value).__name__} has no to_record(); cannot write it on {topic}"
            )
        self.write_record(topic, to_record(), t, index)
        if self._foxglove is not None:
            for fg_topic, record in self._foxglove.value(topic, value, t):
                self.write_record(fg_topic, record, t, index)

    def write_frame(self, frame: StereoFrame) -> None:
        """Write both camera images of a frame, compressed, at their capture times."""
        if not self.config.images:
            return
        for side, image, t, topic in (
            ("left", frame.left, frame.t_left, TOPIC_LEFT_IMAGE),
            ("right", frame.right, frame.t_right, TOPIC_RIGHT_IMAGE),
        ):
            array = np.ascontiguousarray(image, dtype=np.uint8)
            if array.ndim != 3 or array.shape[2] != 3:
                raise RecordingError(
                    f"the {side} image of frame {frame.index} has shape {array.shape}; "
                    "want (H, W, 3) uint8"
                )
            data = encode_image(array, self.config.image_format, self.config.jpeg_quality)
            ns = _time_ns(t, f"{side} image")
            record: dict[str, Any] = {
                "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                "frame_id": side,
                "format": self.config.image_format,
                "data": base64.b64encode(data).decode("ascii"),
                "index": int(frame.index),
                "t": float(t),
                "width": int(array.shape[1]),
                "height": int(array.shape[0]),
            }
            self.write_record(topic, record, t, frame.index)
            if self._foxglove is not None:
                for fg_topic, fg_record in self._foxglove.frame(
                    side, t, array, data, self.config.image_format
                ):
                    self.write_record(fg_topic, fg_record, t, frame.index)

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (fsync if configured)."""
        if self._closed:
            return
        self._writer.flush()
        self._last_flush = self._clock()

    def close(self) -> None:
        """Write the summary and footer and close the file; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._stream.flush()
        finally:
            self._stream.close()
