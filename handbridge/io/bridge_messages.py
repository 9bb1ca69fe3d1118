"""Bridge messages: the envelope, its encoder, and the one decoder that cannot raise.

A message is two ZeroMQ frames: the topic ``hb.<kind>`` (ASCII) and a UTF-8 JSON
envelope ``{"v", "kind", "seq", "t", "sent", "body"}`` (see `handbridge.io.bridge`).
Everything a peer sends is untrusted: `decode_message` bounds the size, the JSON nesting
depth, the number of JSON values, every number (finite floats, integers within +-2**53,
no ``NaN``/``Infinity`` literals), the envelope's keys and types and the body's decoded
value, and turns anything else into a `Dropped` with a reason. It never raises (a decoder
that fails in an unforeseen way is caught and counted as ``"body"``), so no message can
stop a subscriber.
"""

from __future__ import annotations

import functools
import json
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ParamSpec

import numpy as np

from handbridge.errors import BridgeError, choices

_P = ParamSpec("_P")

BRIDGE_VERSION = 1
"""Version of the message envelope; a message of another version is dropped and counted."""
TOPIC_PREFIX = "hb."
MAX_BYTES = 1 << 20
"""Default cap on one received message [bytes]."""

KIND_TYPES: dict[str, tuple[str, str] | None] = {
    "pose": ("handbridge.hand.pose", "HandPose"),
    "observation": ("handbridge.vision.observation", "HandObservation"),
    "command": ("handbridge.retarget.command", "RobotCommand"),
    "state": ("handbridge.sim.state", "SimState"),
    "heartbeat": None,
}
"""Message kinds and the value type (module, class) whose ``from_record`` decodes the body."""
KINDS: tuple[str, ...] = tuple(KIND_TYPES)
ENVELOPE_KEYS = frozenset({"v", "kind", "seq", "t", "sent", "body"})

DROP_REASONS: tuple[str, ...] = (
    "oversize",
    "frames",
    "topic",
    "json",
    "depth",
    "number",
    "envelope",
    "version",
    "kind",
    "body",
)
"""Why a message is dropped: larger than the cap, not two frames, unknown topic, not JSON
(or not UTF-8), nested too deep or too many values, a number out of range (non-finite,
too large an integer), envelope keys or types wrong, another version, envelope kind not
the topic's, a body that does not decode to a valid value."""

MAX_INT = 2**53
"""Largest integer magnitude a message may hold (exact in a float64)."""

Decoder = Callable[[dict[str, Any]], Any]


@dataclass(frozen=True)
class MessageLimits:
    """Bounds on one received message."""

    max_bytes: int = MAX_BYTES
    """Largest message, all frames together [bytes]."""
    max_depth: int = 16
    """Deepest nesting of JSON arrays/objects (a record is 4 deep)."""
    max_values: int = 100_000
    """Most JSON values (objects, arrays, strings, numbers) in one envelope."""

    def __post_init__(self) -> None:
        if not (isinstance(self.max_bytes, int) and 64 <= self.max_bytes <= 1 << 30):
            raise BridgeError(
                f"max_bytes must be an integer in [64, 2**30], got {self.max_bytes!r}"
            )
        if not (isinstance(self.max_depth, int) and 2 <= self.max_depth <= 64):
            raise BridgeError(f"max_depth must be an integer in [2, 64], got {self.max_depth!r}")
        if not (isinstance(self.max_values, int) and self.max_values >= 16):
            raise BridgeError(f"max_values must be an integer >= 16, got {self.max_values!r}")


@dataclass(frozen=True)
class BridgeMessage:
    """A received, validated message."""

    kind: str
    seq: int
    """Frame index."""
    t: float
    """Frame time on the sender's clock [s]."""
    sent: float
    """Wall-clock send time [s]."""
    received: float
    """Wall-clock receive time [s]."""
    body: dict[str, Any]
    value: Any
    """The decoded value (e.g. a `RobotCommand`), None for heartbeats."""

    @property
    def latency(self) -> float:
        """received - sent [s]."""
        return self.received - self.sent


@dataclass(frozen=True)
class Dropped:
    """A message refused by `decode_message`."""

    reason: str
    """One of `DROP_REASONS`."""
    detail: str
    """What was wrong, short (for the log)."""


def encode_message(kind: str, body: Mapping[str, Any], t: float, seq: int) -> list[bytes]:
    """The two frames of a message (topic, JSON envelope).

    Raises:
        BridgeError: an unknown kind, or a body that is not strict JSON (NaN, inf).
    """
    if kind not in KIND_TYPES:
        raise BridgeError(f"message kind {kind!r} unknown; valid: {choices(KINDS)}")
    envelope = {
        "v": BRIDGE_VERSION,
        "kind": kind,
        "seq": int(seq),
        "t": float(t),
        "sent": time.time(),
        "body": dict(body),
    }
    try:
        text = json.dumps(envelope, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise BridgeError(f"cannot encode a {kind!r} message as strict JSON: {exc}") from None
    return [f"{TOPIC_PREFIX}{kind}".encode("ascii"), text.encode()]


# A JSON string with its escapes, unrolled so that it never backtracks.
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_OPEN = np.zeros(256, dtype=np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1


class _NumberError(ValueError):
    pass


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _NumberError(f"number {text[:24]!r} is not a finite float64")
    return value


def _int(text: str) -> int:
    if len(text) > 17:  # more digits than 2**53 has: refuse before converting
        raise _NumberError(f"integer of {len(text)} digits exceeds +-2**53")
    value = int(text)
    if abs(value) > MAX_INT:
        raise _NumberError(f"integer {value} exceeds +-2**53")
    return value


def _constant(text: str) -> Any:
    raise _NumberError(f"{text} is not JSON")


def _nesting(data: bytes, limit: int) -> int:
    """Deepest array/object nesting of a JSON text, strings ignored (vectorised); a text
    with at most ``limit`` opening brackets is at most that deep, and is not scanned."""
    opening = data.count(b"[") + data.count(b"{")
    if opening <= limit:
        return opening
    structure = _STRING.sub(b'""', data)
    if not structure:
        return 0
    steps = _OPEN[np.frombuffer(structure, dtype=np.uint8)].astype(np.int32)
    return int(np.cumsum(steps).max(initial=0))


def _count_values(value: Any, limit: int) -> int:
    """How many JSON values ``value`` holds, stopping past ``limit`` (iterative)."""
    count = 0
    stack = [value]
    while stack and count <= limit:
        item = stack.pop()
        count += 1
        if isinstance(item, dict):
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return count


def parse_json(data: bytes, limits: MessageLimits) -> Any | Dropped:
    """Strict, bounded JSON: the value, or a `Dropped` saying why not. Never raises."""
    try:
        depth = _nesting(data, limits.max_depth)
        if depth > limits.max_depth:
            return Dropped("depth", f"JSON nested {depth} deep > {limits.max_depth}")
        value = json.loads(
            data.decode("utf-8"),
            parse_float=_float,
            parse_int=_int,
            parse_constant=_constant,
        )
    except _NumberError as exc:
        return Dropped("number", str(exc))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        return Dropped("json", str(exc)[:80])
    # Every value but a container's first follows a comma: a cheap upper bound first.
    bound = data.count(b",") + data.count(b"[") + data.count(b"{") + 1
    if bound > limits.max_values and _count_values(value, limits.max_values) > limits.max_values:
        return Dropped("depth", f"more than {limits.max_values} JSON values")
    return value


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _never_raising(
    decode: Callable[_P, BridgeMessage | Dropped | None],
) -> Callable[_P, BridgeMessage | Dropped | None]:
    """``decode`` with any exception it raises returned as a `Dropped` body: the last line
    of defence, a peer must not stop us."""

    @functools.wraps(decode)
    def safe(*args: _P.args, **kwargs: _P.kwargs) -> BridgeMessage | Dropped | None:
        try:
            return decode(*args, **kwargs)
        except Exception as exc:
            return Dropped("body", f"{type(exc).__name__}: {str(exc)[:100]}")

    return safe


@_never_raising
def decode_message(
    frames: list[bytes],
    decoders: Mapping[str, Decoder | None],
    limits: MessageLimits,
    received: float,
) -> BridgeMessage | Dropped | None:
    """Validate and decode one received message; never raises.

    Args:
        frames: the ZeroMQ frames as received.
        decoders: kinds this side wants -> body decoder (None: the body must be empty).
        limits: size, depth and value-count bounds.
        received: wall-clock receive time [s].

    Returns:
        The message, a `Dropped` (reason and detail), or None for a valid kind this side
        did not ask for.
    """
    size = sum(len(f) for f in frames)
    if size > limits.max_bytes:
        return Dropped("oversize", f"{size} bytes > cap {limits.max_bytes}")
    if len(frames) != 2:
        return Dropped("frames", f"{len(frames)} frames, want 2 (topic, envelope)")
    topic = frames[0].decode("ascii", errors="replace")
    kind = topic[len(TOPIC_PREFIX) :]
    if not topic.startswith(TOPIC_PREFIX) or kind not in KIND_TYPES:
        return Dropped("topic", f"topic {topic[:40]!r}")
    if kind not in decoders:
        return None  # a valid kind this side did not ask for
    envelope = parse_json(frames[1], limits)
    if isinstance(envelope, Dropped):
        return envelope
    if not isinstance(envelope, dict) or set(envelope) != ENVELOPE_KEYS:
        keys = sorted(envelope)[:8] if isinstance(envelope, dict) else type(envelope).__name__
        return Dropped("envelope", f"keys {keys}, want {sorted(ENVELOPE_KEYS)}")
    if envelope["v"] != BRIDGE_VERSION:
        return Dropped(
            "version", f"version {envelope['v']!r:.20}, this side speaks {BRIDGE_VERSION}"
        )
    if envelope["kind"] != kind:
        return Dropped("kind", f"envelope kind {envelope['kind']!r:.20} on topic {topic!r}")
    seq, t, sent, body = envelope["seq"], envelope["t"], envelope["sent"], envelope["body"]
    if (
        not isinstance(seq, int)
        or isinstance(seq, bool)
        or seq < 0
        or not _is_number(t)
        or not _is_number(sent)
        or not isinstance(body, dict)
    ):
        return Dropped("envelope", "seq/t/sent/body of the wrong type")
    decoder = decoders[kind]
    value = None
    if decoder is not None:
        try:
            value = decoder(body)
        except Exception as exc:  # any decoder failure marks the body invalid
            return Dropped("body", f"{kind} body does not decode: {str(exc)[:120]}")
    elif body:
        return Dropped("body", f"{kind} message with a non-empty body")
    return BridgeMessage(kind, seq, float(t), float(sent), received, body, value)


__all__ = [
    "BRIDGE_VERSION",
    "DROP_REASONS",
    "ENVELOPE_KEYS",
    "KINDS",
    "KIND_TYPES",
    "MAX_BYTES",
    "MAX_INT",
    "TOPIC_PREFIX",
    "BridgeMessage",
    "Decoder",
    "Dropped",
    "MessageLimits",
    "decode_message",
    "encode_message",
    "parse_json",
]
