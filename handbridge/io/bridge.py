"""Network bridge: ZeroMQ publish/subscribe of poses and robot commands between processes.

The tracker side (``handbridge serve``) publishes; simulators and robots
(``handbridge sim --connect``) subscribe. One message is two ZeroMQ frames:

1. the topic, ``hb.<kind>`` (ASCII), so subscribers filter by kind in ZeroMQ itself;
2. a UTF-8 JSON envelope, schema version `BRIDGE_VERSION`::

       {"v": 1, "kind": "command", "seq": 17, "t": 1.133, "sent": 1765612345.123,
        "body": <RobotCommand.to_record()>}

   ``seq`` is the frame index, ``t`` the frame time [s] on the sender's clock, ``sent`` the
   wall-clock send time [s] (``time.time()``; latency = receive time - sent, meaningful on
   one machine or with synchronised clocks), ``body`` the value's ``to_record()``.

Kinds (`KINDS`): "pose" (`HandPose`), "observation" (`HandObservation`), "command"
(`RobotCommand`), "state" (`SimState`), "heartbeat" (empty body, sent while no hand).

Safety:
  - Publishers bind to the loopback interface unless told otherwise; any endpoint whose
    host is not loopback (including ``*``) needs CURVE keys, or the bridge refuses to
    start (`BridgeError`). With keys, the publisher is a CURVE server that accepts only
    the client public keys in its ``authorized/`` folder (ZAP), and every byte is
    encrypted. `make_keys` creates a matching server/client set.
  - Every received message is size-capped (``max_bytes``; libzmq itself drops the
    connection of a peer that sends more than 4x that) and validated (frame count, topic,
    JSON, envelope keys and types, version, the body's ``from_record``) before use; a bad
    one is dropped and counted by reason in `BridgeStats.dropped`, never raised.
  - Send and receive queues are bounded (high-water marks): a slow subscriber loses old
    messages instead of growing memory.
"""

from __future__ import annotations

import errno
import ipaddress
import json
import logging
import math
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import BridgeError, ConfigError, HandbridgeError, choices

log = logging.getLogger(__name__)

BRIDGE_VERSION = 1
"""Version of the message envelope; a message of another version is dropped and counted."""
DEFAULT_PORT = 5556
DEFAULT_ENDPOINT = f"tcp://127.0.0.1:{DEFAULT_PORT}"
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
TRANSPORTS: tuple[str, ...] = ("tcp", "ipc", "inproc")
_ENVELOPE_KEYS = frozenset({"v", "kind", "seq", "t", "sent", "body"})

Decoder = Callable[[dict[str, Any]], Any]


# --------------------------------------------------------------------------- endpoints


@dataclass(frozen=True)
class Endpoint:
    """A parsed ZeroMQ endpoint."""

    url: str
    transport: str
    host: str
    """Host for tcp ("" for ipc/inproc)."""
    port: int | None

    @property
    def is_loopback(self) -> bool:
        """Whether only this machine can reach it (loopback tcp, ipc, inproc)."""
        if self.transport != "tcp":
            return True
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False


def parse_endpoint(url: str) -> Endpoint:
    """Parse ``tcp://HOST:PORT``, ``ipc://PATH`` or ``inproc://NAME``.

    Raises:
        BridgeError: another transport, a missing or bad port.
    """
    parts = urlsplit(url)
    if parts.scheme not in TRANSPORTS:
        raise BridgeError(
            f"endpoint {url!r} has transport {parts.scheme!r}; valid: {choices(TRANSPORTS)} "
            "(e.g. tcp://127.0.0.1:5556)"
        )
    if parts.scheme != "tcp":
        return Endpoint(url, parts.scheme, "", None)
    try:
        port = parts.port
    except ValueError:
        port = None
    host = parts.hostname or ""
    if port is None or not host:
        raise BridgeError(f"endpoint {url!r} needs a host and a port: tcp://HOST:PORT")
    if parts.netloc.startswith("*"):
        host = "*"
    return Endpoint(url, "tcp", host, port)


# --------------------------------------------------------------------------- keys


@dataclass(frozen=True)
class CurveKeys:
    """CURVE key material of one side of the bridge (Z85-encoded keys).

    A server folder holds ``server.key_secret`` and ``authorized/*.key`` (client public
    keys it accepts); a client folder holds ``client.key_secret`` and ``server.key``.
    """

    public: bytes
    secret: bytes
    server_public: bytes | None
    """The server's public key (clients only)."""
    authorized: Path | None
    """Folder of accepted client public keys (servers only)."""

    @classmethod
    def load(cls, folder: str | Path, role: str) -> CurveKeys:
        """Read a key folder made by `make_keys` for role "server" or "client".

        Raises:
            BridgeError: a missing file, a file without keys, an empty authorized folder.
        """
        import zmq.auth

        if role not in ("server", "client"):
            raise ConfigError(f"role {role!r} unknown; valid: {choices(('server', 'client'))}")
        folder = Path(folder)
        secret_file = folder / f"{role}.key_secret"
        try:
            public, secret = zmq.auth.load_certificate(secret_file)
        except (OSError, ValueError) as exc:
            raise BridgeError(
                f"no {role} secret key in {str(folder)!r} (want {secret_file.name}; make a "
                f"set with handbridge serve --make-keys DIR): {exc}"
            ) from None
        if secret is None:
            raise BridgeError(f"{str(secret_file)!r} holds no secret key")
        if role == "client":
            try:
                server_public, _ = zmq.auth.load_certificate(folder / "server.key")
            except (OSError, ValueError) as exc:
                raise BridgeError(
                    f"no server.key in client key folder {str(folder)!r}: {exc}"
                ) from None
            return cls(public, secret, server_public, None)
        authorized = folder / "authorized"
        if not authorized.is_dir() or not any(authorized.glob("*.key")):
            raise BridgeError(
                f"server key folder {str(folder)!r} has no authorized/*.key client keys; "
                "without them no subscriber could connect"
            )
        return cls(public, secret, None, authorized)


def make_keys(folder: str | Path) -> tuple[Path, Path]:
    """Create a CURVE key set: ``folder/server`` and ``folder/client``.

    Copy ``client/`` to the subscribing machine; keep ``server/`` on the publisher. The
    client's public key is already authorized on the server.

    Returns:
        (server folder, client folder).

    Raises:
        BridgeError: the folder already holds keys (never overwritten).
    """
    import shutil

    import zmq.auth

    root = Path(folder)
    server, client = root / "server", root / "client"
    if server.exists() or client.exists():
        raise BridgeError(f"{str(root)!r} already holds keys; refusing to overwrite them")
    (server / "authorized").mkdir(parents=True)
    client.mkdir(parents=True)
    zmq.auth.create_certificates(server, "server")
    zmq.auth.create_certificates(client, "client")
    shutil.copy(server / "server.key", client / "server.key")
    shutil.copy(client / "client.key", server / "authorized" / "client.key")
    (server / "server.key_secret").chmod(0o600)
    (client / "client.key_secret").chmod(0o600)
    return server, client


# --------------------------------------------------------------------------- messages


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
class BridgeStats:
    """What a subscriber received so far."""

    received: int
    accepted: int
    dropped: dict[str, int]
    """Dropped messages by reason ("oversize", "frames", "topic", "json", "envelope",
    "version", "kind", "body")."""
    latency_p50: float
    """Median latency of the last (up to 10000) accepted messages [s] (nan if none)."""
    latency_p95: float

    @property
    def dropped_total(self) -> int:
        """All dropped messages."""
        return sum(self.dropped.values())


def encode_message(kind: str, body: Mapping[str, Any], t: float, seq: int) -> list[bytes]:
    """The two frames of a message (topic, JSON envelope); see the module docstring."""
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
    return [
        f"{TOPIC_PREFIX}{kind}".encode("ascii"),
        json.dumps(envelope, separators=(",", ":")).encode(),
    ]


def _default_decoder(kind: str) -> Decoder | None:
    import importlib

    spec = KIND_TYPES[kind]
    if spec is None:
        return None
    module_name, class_name = spec
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError):
        raise BridgeError(
            f"cannot decode {kind!r} messages: {module_name}.{class_name} is not available"
        ) from None
    decoder: Decoder = cls.from_record
    return decoder


class _Socket:
    """Context, socket, authenticator; closed together."""

    def __init__(self, socket_type: int, endpoint: Endpoint):
        import zmq

        self.endpoint = endpoint
        self.context = zmq.Context()
        self.socket = self.context.socket(socket_type)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.auth: Any = None

    def close(self) -> None:
        if self.auth is not None:
            self.auth.stop()
            self.auth = None
        self.socket.close(0)
        self.context.term()


def _check_exposure(endpoint: Endpoint, keys: object | None, what: str) -> None:
    if not endpoint.is_loopback and keys is None:
        raise BridgeError(
            f"refusing to {what} {endpoint.url!r} without authentication: host "
            f"{endpoint.host!r} is not loopback. Give CURVE keys (handbridge serve "
            "--make-keys DIR, then --keys DIR/server and --keys DIR/client), or use "
            f"{DEFAULT_ENDPOINT}"
        )


class Publisher(Closeable):
    """Publishes messages on an endpoint it binds.

    Args:
        endpoint: where to bind (default loopback ``tcp://127.0.0.1:5556``).
        keys: CURVE server keys (a folder for `CurveKeys.load`, or the keys), required
            for a non-loopback endpoint.
        hwm: queued messages per subscriber before old ones are dropped.

    Raises:
        BridgeError: the port is in use, the endpoint is exposed without keys, bad keys.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_ENDPOINT,
        *,
        keys: str | Path | CurveKeys | None = None,
        hwm: int = 100,
    ):
        import zmq

        self.endpoint = parse_endpoint(endpoint)
        curve = CurveKeys.load(keys, "server") if isinstance(keys, str | Path) else keys
        _check_exposure(self.endpoint, curve, "publish on")
        self._sock = _Socket(zmq.PUB, self.endpoint)
        socket = self._sock.socket
        try:
            socket.setsockopt(zmq.SNDHWM, hwm)
            if curve is not None:
                from zmq.auth.thread import ThreadAuthenticator

                auth = ThreadAuthenticator(self._sock.context)
                auth.start()
                auth.configure_curve(domain="*", location=str(curve.authorized))
                self._sock.auth = auth
                socket.curve_secretkey = curve.secret
                socket.curve_publickey = curve.public
                socket.curve_server = True
            try:
                socket.bind(self.endpoint.url)
            except zmq.ZMQError as exc:
                if exc.errno == errno.EADDRINUSE:
                    raise BridgeError(
                        f"cannot publish on {self.endpoint.url!r}: port {self.endpoint.port} "
                        "is in use (another handbridge serve?); choose another --port"
                    ) from None
                raise BridgeError(f"cannot bind {self.endpoint.url!r}: {exc}") from None
            self.url: str = socket.getsockopt_string(zmq.LAST_ENDPOINT)
            """The bound endpoint (with the real port when bound to port 0)."""
        except BaseException:
            self._sock.close()
            raise
        self.sent = 0
        self.curve = curve is not None

    def publish(self, kind: str, value: Any, t: float, seq: int) -> None:
        """Send a value (its ``to_record()``) or a record dict as a message of ``kind``."""
        import zmq

        body = value.to_record() if hasattr(value, "to_record") else value
        if not isinstance(body, Mapping):
            raise BridgeError(f"cannot publish {type(value).__name__}: not a record or value type")
        frames = encode_message(kind, body, t, seq)
        try:
            self._sock.socket.send_multipart(frames, flags=zmq.NOBLOCK)
        except zmq.Again:  # the queue is full: drop (bounded memory), say so once in a while
            log.debug("bridge queue full; dropped a %s message", kind)
            return
        self.sent += 1

    def close(self) -> None:
        """Close the socket; idempotent."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None  # type: ignore[assignment]


class Subscriber(Closeable):
    """Receives, validates and decodes messages from a publisher.

    Args:
        endpoint: the publisher's endpoint to connect to.
        kinds: kinds to receive (default: all).
        keys: CURVE client keys (folder or keys), required for a non-loopback endpoint.
        max_bytes: cap on one message [bytes]; larger ones are dropped and counted.
        decoders: kind -> function turning a body into a value (default: the value
            types' ``from_record``); a decoder that raises marks the message invalid.
        hwm: queued messages before old ones are dropped.

    Raises:
        BridgeError: the endpoint is exposed without keys, bad keys, unknown kinds.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_ENDPOINT,
        *,
        kinds: Iterable[str] | None = None,
        keys: str | Path | CurveKeys | None = None,
        max_bytes: int = MAX_BYTES,
        decoders: Mapping[str, Decoder | None] | None = None,
        hwm: int = 100,
    ):
        import zmq

        self.endpoint = parse_endpoint(endpoint)
        self.kinds = tuple(KINDS if kinds is None else kinds)
        unknown = [k for k in self.kinds if k not in KIND_TYPES]
        if unknown:
            raise BridgeError(f"message kinds {unknown} unknown; valid: {choices(KINDS)}")
        if max_bytes < 64:
            raise ConfigError(f"max_bytes must be >= 64, got {max_bytes!r}")
        curve = CurveKeys.load(keys, "client") if isinstance(keys, str | Path) else keys
        _check_exposure(self.endpoint, curve, "subscribe to")
        self.max_bytes = int(max_bytes)
        self._decoders: dict[str, Decoder | None] = {}
        for kind in self.kinds:
            if decoders is not None and kind in decoders:
                self._decoders[kind] = decoders[kind]
            else:
                self._decoders[kind] = _default_decoder(kind)
        self._sock = _Socket(zmq.SUB, self.endpoint)
        socket = self._sock.socket
        try:
            socket.setsockopt(zmq.RCVHWM, hwm)
            socket.setsockopt(zmq.MAXMSGSIZE, 4 * self.max_bytes)
            if curve is not None:
                socket.curve_secretkey = curve.secret
                socket.curve_publickey = curve.public
                socket.curve_serverkey = curve.server_public
            # Subscribe to the whole prefix so that malformed topics are seen and counted.
            socket.setsockopt(zmq.SUBSCRIBE, TOPIC_PREFIX.encode())
            socket.connect(self.endpoint.url)
        except zmq.ZMQError as exc:
            self._sock.close()
            raise BridgeError(f"cannot connect to {self.endpoint.url!r}: {exc}") from None
        self._received = 0
        self._accepted = 0
        self._dropped: Counter[str] = Counter()
        self._latencies: deque[float] = deque(maxlen=10_000)

    @property
    def stats(self) -> BridgeStats:
        """Counts and latency so far."""
        lat = np.asarray(self._latencies, dtype=float)
        return BridgeStats(
            received=self._received,
            accepted=self._accepted,
            dropped=dict(self._dropped),
            latency_p50=float(np.median(lat)) if lat.size else math.nan,
            latency_p95=float(np.percentile(lat, 95)) if lat.size else math.nan,
        )

    def _drop(self, reason: str, detail: str) -> None:
        self._dropped[reason] += 1
        n = self._dropped[reason]
        # The first few of each reason are warned about, then only every 1000th.
        level = logging.WARNING if n <= 3 or n % 1000 == 0 else logging.DEBUG
        log.log(level, "bridge: dropped a message (%s, %d so far): %s", reason, n, detail)

    def _validate(self, frames: list[bytes], received: float) -> BridgeMessage | None:
        size = sum(len(f) for f in frames)
        if size > self.max_bytes:
            self._drop("oversize", f"{size} bytes > cap {self.max_bytes}")
            return None
        if len(frames) != 2:
            self._drop("frames", f"{len(frames)} frames, want 2 (topic, envelope)")
            return None
        topic = frames[0].decode("ascii", errors="replace")
        kind = topic[len(TOPIC_PREFIX) :]
        if not topic.startswith(TOPIC_PREFIX) or kind not in KIND_TYPES:
            self._drop("topic", f"topic {topic[:40]!r}")
            return None
        if kind not in self._decoders:
            return None  # a valid kind this subscriber did not ask for
        try:
            envelope = json.loads(frames[1])
        except (ValueError, UnicodeDecodeError) as exc:
            self._drop("json", str(exc)[:80])
            return None
        if not isinstance(envelope, dict) or set(envelope) != _ENVELOPE_KEYS:
            keys = sorted(envelope) if isinstance(envelope, dict) else type(envelope).__name__
            self._drop("envelope", f"keys {keys}, want {sorted(_ENVELOPE_KEYS)}")
            return None
        if envelope["v"] != BRIDGE_VERSION:
            self._drop("version", f"version {envelope['v']!r}, this side speaks {BRIDGE_VERSION}")
            return None
        if envelope["kind"] != kind:
            self._drop("kind", f"envelope kind {envelope['kind']!r} on topic {topic!r}")
            return None
        seq, t, sent, body = envelope["seq"], envelope["t"], envelope["sent"], envelope["body"]
        if (
            not isinstance(seq, int)
            or isinstance(seq, bool)
            or seq < 0
            or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in (t, sent)
            )
            or not isinstance(body, dict)
        ):
            self._drop("envelope", "seq/t/sent/body of the wrong type")
            return None
        decoder = self._decoders[kind]
        value = None
        if decoder is not None:
            try:
                value = decoder(body)
            except (HandbridgeError, KeyError, TypeError, ValueError, IndexError) as exc:
                self._drop("body", f"{kind} body does not decode: {str(exc)[:120]}")
                return None
        elif body:
            self._drop("body", f"{kind} message with a non-empty body")
            return None
        return BridgeMessage(kind, seq, float(t), float(sent), received, body, value)

    def receive(self, timeout: float = 1.0) -> BridgeMessage | None:
        """The next valid message, waiting up to ``timeout`` [s]; None if none came.

        Invalid messages met on the way are dropped and counted (`stats`).
        """
        import zmq

        deadline = time.monotonic() + max(0.0, timeout)
        socket = self._sock.socket
        while True:
            remaining = deadline - time.monotonic()
            if not socket.poll(max(0, int(remaining * 1000)), zmq.POLLIN):
                return None
            while True:
                try:
                    frames = socket.recv_multipart(flags=zmq.NOBLOCK)
                except zmq.Again:
                    break
                self._received += 1
                message = self._validate(frames, time.time())
                if message is not None:
                    self._accepted += 1
                    self._latencies.append(message.latency)
                    return message
            if time.monotonic() >= deadline:
                return None

    def close(self) -> None:
        """Close the socket; idempotent."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None  # type: ignore[assignment]


__all__ = [
    "BRIDGE_VERSION",
    "DEFAULT_ENDPOINT",
    "DEFAULT_PORT",
    "KINDS",
    "KIND_TYPES",
    "MAX_BYTES",
    "TRANSPORTS",
    "BridgeMessage",
    "BridgeStats",
    "CurveKeys",
    "Endpoint",
    "Publisher",
    "Subscriber",
    "encode_message",
    "make_keys",
    "parse_endpoint",
]
