"""Captures for programming by demonstration: MCAP files with JSON-schema channels.

A capture is one MCAP file (https://mcap.dev) whose messages are JSON documents, each
channel described by a JSON schema (``jsonschema`` encoding), so that generic tools
(Foxglove, the ``mcap`` CLI) can read it too. Images follow foxglove.CompressedImage's
field names (``format`` zstd/png/jpeg, ``data`` base64, ``timestamp`` {sec, nsec},
``frame_id``) plus ``index``, ``t`` [s], ``width`` and ``height`` [px]; "zstd" (raw BGR
bytes, zstd-compressed: lossless and ~40x faster than PNG on camera images) is this
project's own, "png" and "jpeg" open in any viewer.

| topic | message | ``log_time`` |
|---|---|---|
| ``/camera/{left,right}/image`` | compressed image (`IMAGE_SCHEMA`) | its capture time |
| ``/hand/observation`` | `HandObservation.to_record()` | frame time |
| ``/hand/pose`` | `HandPose.to_record()` | frame time |
| ``/robot/command`` | `RobotCommand.to_record()` | frame time |
| ``/sim/state`` | `SimState.to_record()` | frame time |
| ``/pipeline/frame`` | per-frame timings [s] and flags | frame time |

Every message's ``sequence`` is its frame index; ``publish_time`` is when it was written
(host clock). Arrays inside records are `handbridge.serial` array records, so values read
back bit-exactly. The file's ``handbridge`` metadata record names the format version,
robot, side, stereo rig and anything the caller adds.

Crash safety: messages are grouped into chunks (CRC-checked, compressed) which go straight
to the operating system when they close; a chunk closes at ``chunk_size`` bytes or after
``flush_interval`` seconds, whichever comes first. A capture killed outright (SIGKILL,
power loss with ``fsync=True``) therefore keeps every message up to its last closed
chunk, and `CaptureReader` reads such a file up to there and says what it lost.

The reader validates every message: JSON object, the channel's schema (required keys,
JSON types, array records), then the value type's ``from_record``. An invalid message
raises `RecordingError` naming the topic and frame (``strict=True``, the default) or is
dropped and counted (``strict=False``).
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import ConfigError, HandbridgeError, RecordingError, choices
from handbridge.stereo.frame import StereoFrame

log = logging.getLogger(__name__)

CAPTURE_FORMAT = "handbridge-capture"
CAPTURE_VERSION = 1
"""Version of the capture layout written here; the reader accepts `SUPPORTED_VERSIONS`."""
SUPPORTED_VERSIONS: tuple[int, ...] = (1,)

TOPIC_LEFT_IMAGE = "/camera/left/image"
TOPIC_RIGHT_IMAGE = "/camera/right/image"
TOPIC_OBSERVATION = "/hand/observation"
TOPIC_POSE = "/hand/pose"
TOPIC_COMMAND = "/robot/command"
TOPIC_STATE = "/sim/state"
TOPIC_FRAME = "/pipeline/frame"

VALUE_TOPICS: dict[str, tuple[str, str]] = {
    TOPIC_OBSERVATION: ("handbridge.vision.observation", "HandObservation"),
    TOPIC_POSE: ("handbridge.hand.pose", "HandPose"),
    TOPIC_COMMAND: ("handbridge.retarget.command", "RobotCommand"),
    TOPIC_STATE: ("handbridge.sim.state", "SimState"),
}
"""Topics holding a boundary value type: (module, class) whose ``from_record`` decodes it."""

ImageFormat = Literal["zstd", "png", "jpeg"]
Compression = Literal["zstd", "lz4", "none"]
IMAGE_FORMATS: tuple[str, ...] = ("zstd", "png", "jpeg")
"""Camera image encodings: "zstd" (raw BGR bytes, zstd level 1: lossless and fast, ~1 ms a
640x480 image, handbridge-specific), "png" (lossless, standard, 5-50 ms), "jpeg" (lossy,
small, standard; replays approximately)."""
MAX_IMAGE_SIDE = 8192
"""Largest image width or height [px] the reader accepts (bounds decompression)."""
COMPRESSIONS: tuple[str, ...] = ("zstd", "lz4", "none")

MAX_RECORD_BYTES = 256 * 2**20
"""Largest MCAP record the reader accepts [bytes] (a corrupt length cannot exhaust memory)."""

_ARRAY_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "numpy array: raw little-endian bytes in base64 (handbridge.serial)",
    "properties": {
        "dtype": {"type": "string"},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        "b64": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["dtype", "shape", "b64"],
    "additionalProperties": False,
}

IMAGE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "handbridge.CompressedImage",
    "description": "One camera image, compressed (field names follow foxglove.CompressedImage)",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
            "required": ["sec", "nsec"],
        },
        "frame_id": {"type": "string", "enum": ["left", "right"]},
        "format": {"type": "string", "enum": list(IMAGE_FORMATS)},
        "data": {"type": "string", "contentEncoding": "base64"},
        "index": {"type": "integer", "minimum": 0, "description": "frame index"},
        "t": {"type": "number", "description": "capture time [s]"},
        "width": {"type": "integer", "description": "[px], for the zstd format"},
        "height": {"type": "integer", "description": "[px], for the zstd format"},
    },
    "required": ["timestamp", "frame_id", "format", "data", "index", "t"],
}


def _json_type(value: Any) -> list[str]:
    if isinstance(value, bool):
        return ["boolean"]
    if isinstance(value, int | float):
        return ["number"]
    if isinstance(value, str):
        return ["string"]
    if isinstance(value, list):
        return ["array"]
    if isinstance(value, dict):
        return ["object"]
    return ["null"]


def schema_for_record(title: str, record: Mapping[str, Any]) -> dict[str, Any]:
    """A JSON schema describing records shaped like ``record`` (its first message).

    Every key of the sample is required; array records are referenced as
    ``#/$defs/array``; every property may also be ``null`` (optional values such as a
    missing contour are ``None`` in some frames and arrays in others).
    """
    properties: dict[str, Any] = {}
    for key, value in record.items():
        if isinstance(value, dict) and set(value) == {"dtype", "shape", "b64"}:
            properties[key] = {"anyOf": [{"$ref": "#/$defs/array"}, {"type": "null"}]}
        else:
            kinds = _json_type(value)
            properties[key] = {"type": sorted({*kinds, "null"})}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": sorted(record),
        "$defs": {"array": _ARRAY_SCHEMA},
    }


def validate_record(schema: Mapping[str, Any], record: Any) -> str | None:
    """Check a decoded message against a channel schema made here; the problem, or None.

    Covers what `schema_for_record` and `IMAGE_SCHEMA` express: object type, required
    keys, per-property JSON types and enums, and the shape of array records.
    """
    if not isinstance(record, dict):
        return f"message is a JSON {_json_type(record)[0]}, not an object"
    missing = [k for k in schema.get("required", ()) if k not in record]
    if missing:
        return f"missing keys {missing}"
    for key, spec in schema.get("properties", {}).items():
        if key not in record:
            continue
        value = record[key]
        problem = _check_property(spec, value)
        if problem:
            return f"key {key!r}: {problem}"
    return None


def _check_property(spec: Mapping[str, Any], value: Any) -> str | None:
    if "anyOf" in spec:
        if value is None:
            return None
        if not (isinstance(value, dict) and set(value) == {"dtype", "shape", "b64"}):
            return "not an array record"
        shape = value["shape"]
        if not (isinstance(value["dtype"], str) and isinstance(value["b64"], str)):
            return "array record with non-string dtype or data"
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
        ):
            return "array record with a bad shape"
        return None
    kinds = spec.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else list(kinds)
        actual = _json_type(value)[0]
        if actual == "number" and "integer" in kinds and float(value).is_integer():
            actual = "integer"
        if actual not in kinds and not (actual == "integer" and "number" in kinds):
            return f"is a JSON {actual}, want {' or '.join(kinds)}"
    if "enum" in spec and value not in spec["enum"]:
        return f"{value!r} is not one of {choices(spec['enum'])}"
    return None


def encode_image(image: np.ndarray, image_format: str, jpeg_quality: int = 90) -> bytes:
    """(H, W, 3) uint8 BGR image -> bytes in ``image_format`` (see `IMAGE_FORMATS`)."""
    if image_format == "zstd":
        import zstandard

        return bytes(zstandard.ZstdCompressor(level=1).compress(image.tobytes()))
    import cv2

    if image_format == "png":
        ok, encoded = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    elif image_format == "jpeg":
        ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    else:
        raise RecordingError(
            f"image format {image_format!r} unknown; valid: {choices(IMAGE_FORMATS)}"
        )
    if not ok:
        raise RecordingError(f"OpenCV cannot encode a {image.shape} image as {image_format}")
    return bytes(encoded.tobytes())


def decode_image(data: bytes, image_format: str, width: int, height: int) -> np.ndarray | None:
    """Bytes from `encode_image` -> (H, W, 3) uint8 BGR, or None if they do not decode."""
    if image_format == "zstd":
        import zstandard

        if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE):
            return None
        size = width * height * 3
        try:
            raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError:
            return None
        if len(raw) != size:
            return None
        return np.frombuffer(raw, np.uint8).reshape(height, width, 3).copy()
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None or (width and (image.shape[1], image.shape[0]) != (width, height)):
        return None
    return np.ascontiguousarray(image)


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
        if self.chunk_size < 1024:
            raise ConfigError(f"chunk_size must be >= 1024 bytes, got {self.chunk_size!r}")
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


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class CaptureMessage:
    """One validated message of a capture."""

    topic: str
    log_time: int
    """Time of the value [ns] (capture time for images, frame time otherwise)."""
    sequence: int
    """Frame index."""
    record: dict[str, Any]
    """The decoded JSON record."""

    @property
    def t(self) -> float:
        """``log_time`` in seconds."""
        return self.log_time / 1e9


@dataclass(frozen=True)
class CaptureSummary:
    """What a capture holds (counted by reading it through)."""

    path: Path
    version: int
    metadata: dict[str, str]
    counts: dict[str, int]
    """Valid messages per topic."""
    image_pairs: int
    """Frames with both camera images."""
    start: float
    """First message time [s]."""
    end: float
    """Last message time [s]."""
    truncated: str | None
    """Why reading stopped before the footer (a killed capture), or None."""
    invalid: int = 0
    """Messages dropped as invalid."""
    frames: int = field(default=0)
    """Distinct frame indices seen."""

    @property
    def duration(self) -> float:
        """end - start [s]."""
        return max(0.0, self.end - self.start)


class CaptureReader(Closeable):
    """Reads and validates a capture, tolerating a file cut short by a crash.

    Reading is sequential and holds one chunk in memory at a time. A file without its
    footer (the recorder was killed) is read up to its last complete chunk; `truncated`
    then says so and `CaptureSummary.truncated` carries it.

    Args:
        path: the ``.mcap`` capture.
        strict: raise `RecordingError` on an invalid message (True), or drop and count
            it in `invalid` (False).

    Raises:
        RecordingError: missing file, not an MCAP file, not a handbridge capture, or an
            unsupported version (names the supported ones).
    """

    def __init__(self, path: str | Path, *, strict: bool = True):
        self.path = Path(path)
        self.strict = strict
        if not self.path.is_file():
            raise RecordingError(f"capture {str(self.path)!r} does not exist")
        self.truncated: str | None = None
        self.invalid = 0
        self.invalid_by_topic: Counter[str] = Counter()
        self._summary: CaptureSummary | None = None
        self.metadata = self._read_metadata()
        version = self.metadata.get("version", "")
        if self.metadata.get("format") != CAPTURE_FORMAT:
            raise RecordingError(
                f"{str(self.path)!r} is an MCAP file but not a handbridge capture "
                f"(format {self.metadata.get('format')!r}, want {CAPTURE_FORMAT!r})"
            )
        if not version.isdigit() or int(version) not in SUPPORTED_VERSIONS:
            raise RecordingError(
                f"capture {str(self.path)!r} has version {version!r}; this handbridge reads "
                f"versions {choices(SUPPORTED_VERSIONS)}"
            )
        self.version = int(version)

    def close(self) -> None:
        """Nothing stays open between reads; kept for symmetry with sources."""

    # -- low level

    def _records(self) -> Iterator[Any]:
        """MCAP records in file order; stops (and sets `truncated`) where the file breaks."""
        from mcap.exceptions import EndOfFile, McapError
        from mcap.records import Footer
        from mcap.stream_reader import StreamReader

        try:
            handle = open(self.path, "rb")  # noqa: SIM115 (closed below)
        except OSError as exc:
            raise RecordingError(f"cannot open capture {str(self.path)!r}: {exc}") from None
        seen_footer = False
        count = 0
        try:
            reader = StreamReader(handle, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES)
            records = reader.records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except EndOfFile:
                    self.truncated = (
                        f"capture {str(self.path)!r} ends without its footer after "
                        f"{count} records (the recorder was killed?); read up to its last "
                        "complete chunk"
                    )
                    break
                except (McapError, ValueError, OSError, EOFError) as exc:
                    if count == 0:
                        raise RecordingError(
                            f"{str(self.path)!r} is not a readable MCAP file: {exc}"
                        ) from None
                    self.truncated = (
                        f"capture {str(self.path)!r} is damaged after {count} records "
                        f"({type(exc).__name__}: {exc}); read up to the last intact chunk"
                    )
                    break
                except Exception as exc:  # zstd/lz4/struct errors on a torn chunk
                    if count == 0:
                        raise RecordingError(
                            f"{str(self.path)!r} is not a readable MCAP file: {exc}"
                        ) from None
                    self.truncated = (
                        f"capture {str(self.path)!r} is damaged after {count} records "
                        f"({type(exc).__name__}); read up to the last intact chunk"
                    )
                    break
                count += 1
                if isinstance(record, Footer):
                    seen_footer = True
                yield record
        finally:
            handle.close()
        if self.truncated:
            log.warning("%s", self.truncated)
        elif not seen_footer:  # pragma: no cover (StreamReader stops only at a footer)
            self.truncated = f"capture {str(self.path)!r} has no footer"

    def _read_metadata(self) -> dict[str, str]:
        from mcap.records import Channel, Message, Metadata

        for record in self._records():
            if isinstance(record, Metadata) and record.name == "handbridge":
                self.truncated = None
                return dict(record.metadata)
            if isinstance(record, Channel | Message):
                break
        raise RecordingError(
            f"{str(self.path)!r} has no handbridge metadata record; not a handbridge capture"
        )

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[CaptureMessage]:
        """Validated messages in file order, optionally only on ``topics``."""
        from mcap.records import Channel, Message, Schema

        wanted = None if topics is None else set(topics)
        self.truncated = None
        self.invalid = 0
        self.invalid_by_topic = Counter()
        schemas: dict[int, dict[str, Any]] = {}
        channels: dict[int, tuple[str, dict[str, Any]]] = {}
        for record in self._records():
            if isinstance(record, Schema):
                try:
                    schemas[record.id] = json.loads(record.data)
                except ValueError:
                    schemas[record.id] = {}
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas.get(record.schema_id, {}))
            elif isinstance(record, Message):
                if record.channel_id not in channels:
                    self._reject("?", record.sequence, "message on an unregistered channel")
                    continue
                topic, schema = channels[record.channel_id]
                if wanted is not None and topic not in wanted:
                    continue
                try:
                    decoded = json.loads(record.data)
                except ValueError as exc:
                    self._reject(topic, record.sequence, f"not JSON ({exc})")
                    continue
                problem = validate_record(schema, decoded)
                if problem:
                    self._reject(topic, record.sequence, problem)
                    continue
                yield CaptureMessage(topic, record.log_time, record.sequence, decoded)

    def _reject(self, topic: str, sequence: int, problem: str) -> None:
        message = f"capture {str(self.path)!r}: invalid message on {topic} frame {sequence}: "
        if self.strict:
            raise RecordingError(message + problem)
        self.invalid += 1
        self.invalid_by_topic[topic] += 1
        log.warning("%s%s (dropped)", message, problem)

    # -- values

    def decoded(self, topic: str) -> Iterator[tuple[CaptureMessage, Any]]:
        """(message, value) pairs of a value topic (`VALUE_TOPICS`), via ``from_record``."""
        import importlib

        if topic not in VALUE_TOPICS:
            raise RecordingError(
                f"topic {topic!r} holds no value type; valid: {choices(VALUE_TOPICS)}"
            )
        module_name, class_name = VALUE_TOPICS[topic]
        try:
            cls = getattr(importlib.import_module(module_name), class_name)
        except (ImportError, AttributeError):
            raise RecordingError(
                f"cannot decode {topic}: {module_name}.{class_name} is not available"
            ) from None
        for message in self.messages([topic]):
            try:
                value = cls.from_record(message.record)
            except (HandbridgeError, KeyError, TypeError, ValueError) as exc:
                self._reject(topic, message.sequence, f"{class_name}.from_record failed: {exc}")
                continue
            yield message, value

    def values(self, topic: str) -> Iterator[Any]:
        """The value objects on a value topic (`VALUE_TOPICS`), decoded by ``from_record``."""
        for _, value in self.decoded(topic):
            yield value

    def commands(self) -> Iterator[Any]:
        """The recorded `RobotCommand`s."""
        return self.values(TOPIC_COMMAND)

    def poses(self) -> Iterator[Any]:
        """The recorded `HandPose`s."""
        return self.values(TOPIC_POSE)

    def observations(self) -> Iterator[Any]:
        """The recorded `HandObservation`s."""
        return self.values(TOPIC_OBSERVATION)

    def states(self) -> Iterator[Any]:
        """The recorded `SimState`s."""
        return self.values(TOPIC_STATE)

    def frames(self) -> Iterator[StereoFrame]:
        """Camera image pairs as `StereoFrame`s (decoded; recorded times and indices).

        A left image waits for the right one of the same frame; an unpaired image (the
        other side lost) is skipped and counted in `invalid`.
        """
        pending: CaptureMessage | None = None
        for message in self.messages([TOPIC_LEFT_IMAGE, TOPIC_RIGHT_IMAGE]):
            side = message.record["frame_id"]
            if side == "left":
                if pending is not None:
                    self._reject(TOPIC_LEFT_IMAGE, pending.sequence, "no right image")
                pending = message
                continue
            if pending is None or pending.record["index"] != message.record["index"]:
                self._reject(TOPIC_RIGHT_IMAGE, message.sequence, "no left image")
                pending = None
                continue
            images = []
            for m in (pending, message):
                try:
                    raw = base64.b64decode(m.record["data"], validate=True)
                except ValueError:
                    raw = b""
                rec = m.record
                width, height = int(rec.get("width", 0)), int(rec.get("height", 0))
                images.append(decode_image(raw, rec["format"], width, height))
            pending_left = pending
            pending = None
            if images[0] is None or images[1] is None:
                self._reject(message.topic, message.sequence, "image data does not decode")
                continue
            yield StereoFrame(
                images[0],
                images[1],
                float(pending_left.record["t"]),
                float(message.record["t"]),
                int(message.record["index"]),
            )

    @property
    def summary(self) -> CaptureSummary:
        """Counts per topic, time span, truncation (computed once by reading through)."""
        if self._summary is None:
            counts: Counter[str] = Counter()
            start, end = math.inf, -math.inf
            lefts: set[int] = set()
            pairs = 0
            indices: set[int] = set()
            for message in self.messages():
                counts[message.topic] += 1
                start = min(start, message.t)
                end = max(end, message.t)
                indices.add(message.sequence)
                if message.topic == TOPIC_LEFT_IMAGE:
                    lefts.add(message.sequence)
                elif message.topic == TOPIC_RIGHT_IMAGE and message.sequence in lefts:
                    pairs += 1
            self._summary = CaptureSummary(
                path=self.path,
                version=self.version,
                metadata=dict(self.metadata),
                counts=dict(counts),
                image_pairs=pairs,
                start=start if counts else 0.0,
                end=end if counts else 0.0,
                truncated=self.truncated,
                invalid=self.invalid,
                frames=len(indices),
            )
        return self._summary


__all__ = [
    "CAPTURE_FORMAT",
    "CAPTURE_VERSION",
    "COMPRESSIONS",
    "IMAGE_FORMATS",
    "IMAGE_SCHEMA",
    "MAX_IMAGE_SIDE",
    "MAX_RECORD_BYTES",
    "SUPPORTED_VERSIONS",
    "TOPIC_COMMAND",
    "TOPIC_FRAME",
    "TOPIC_LEFT_IMAGE",
    "TOPIC_OBSERVATION",
    "TOPIC_POSE",
    "TOPIC_RIGHT_IMAGE",
    "TOPIC_STATE",
    "VALUE_TOPICS",
    "CaptureConfig",
    "CaptureMessage",
    "CaptureReader",
    "CaptureSummary",
    "CaptureWriter",
    "decode_image",
    "encode_image",
    "schema_for_record",
    "validate_record",
]
