"""The capture format: topics, versions, the channels' JSON schemas and their validation.

Every channel is described by a JSON schema (``jsonschema`` encoding): images by
`IMAGE_SCHEMA`, value records by `schema_for_record`; `validate_record` checks a
message against its channel's schema (required keys, JSON types, array records).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from handbridge.errors import choices
from handbridge.io.capture.images import IMAGE_FORMATS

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
