"""Captures for programming by demonstration: MCAP files with JSON-schema channels.

The package, one concept per module: `schema` (format version, topics, the channels' JSON
schemas and their validation), `images` (the camera image encodings), `writer`
(`CaptureWriter`, `CaptureConfig`) and `reader` (`CaptureReader`, `CaptureSummary`).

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

from handbridge.io.capture.images import (
    IMAGE_FORMATS,
    MAX_IMAGE_SIDE,
    ImageFormat,
    decode_image,
    encode_image,
)
from handbridge.io.capture.reader import (
    CaptureMessage,
    CaptureReader,
    CaptureSummary,
)
from handbridge.io.capture.schema import (
    CAPTURE_FORMAT,
    CAPTURE_VERSION,
    IMAGE_SCHEMA,
    MAX_RECORD_BYTES,
    SUPPORTED_VERSIONS,
    TOPIC_COMMAND,
    TOPIC_FRAME,
    TOPIC_LEFT_IMAGE,
    TOPIC_OBSERVATION,
    TOPIC_POSE,
    TOPIC_RIGHT_IMAGE,
    TOPIC_STATE,
    VALUE_TOPICS,
    schema_for_record,
    validate_record,
)
from handbridge.io.capture.writer import (
    COMPRESSIONS,
    CaptureConfig,
    CaptureWriter,
    Compression,
)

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
    "Compression",
    "ImageFormat",
    "decode_image",
    "encode_image",
    "schema_for_record",
    "validate_record",
]
