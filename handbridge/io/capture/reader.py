"""Reading a capture: `CaptureReader` validates every message and reads a cut-short file
up to its last complete chunk.
"""

from __future__ import annotations

import base64
import json
import logging
import math
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handbridge.closing import Closeable
from handbridge.errors import HandbridgeError, RecordingError, choices
from handbridge.io.capture.images import decode_image
from handbridge.io.capture.schema import (
    CAPTURE_FORMAT,
    MAX_RECORD_BYTES,
    SUPPORTED_VERSIONS,
    TOPIC_COMMAND,
    TOPIC_LEFT_IMAGE,
    TOPIC_OBSERVATION,
    TOPIC_POSE,
    TOPIC_RIGHT_IMAGE,
    TOPIC_STATE,
    VALUE_TOPICS,
    validate_record,
)
from handbridge.serial import record_decoder
from handbridge.stereo.frame import StereoFrame

log = logging.getLogger(__name__)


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
    """The ``.mcap`` file."""
    version: int
    """Its capture format version (one of `SUPPORTED_VERSIONS`)."""
    metadata: dict[str, str]
    """Its ``handbridge`` metadata record (format, version, robot, side, rig, ...)."""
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
                except Exception as exc:  # also zstd/lz4/struct errors on a torn chunk
                    if count == 0:
                        raise RecordingError(
                            f"{str(self.path)!r} is not a readable MCAP file: {exc}"
                        ) from None
                    known = isinstance(exc, McapError | ValueError | OSError | EOFError)
                    why = f"{type(exc).__name__}: {exc}" if known else type(exc).__name__
                    self.truncated = (
                        f"capture {str(self.path)!r} is damaged after {count} records "
                        f"({why}); read up to the last intact chunk"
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
        if topic not in VALUE_TOPICS:
            raise RecordingError(
                f"topic {topic!r} holds no value type; valid: {choices(VALUE_TOPICS)}"
            )
        class_name = VALUE_TOPICS[topic][1]
        from_record = record_decoder(VALUE_TOPICS[topic], topic, RecordingError)
        for message in self.messages([topic]):
            try:
                value = from_record(message.record)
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
