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
  - Every socket has a libzmq message-size cap (``ZMQ_MAXMSGSIZE``) in the direction it
    receives: a subscriber twice ``max_bytes``, a publisher `SUBSCRIPTION_MAX_BYTES` (what it
    receives are subscriptions). libzmq drops the connection of a peer that sends more;
    the subscriber then reconnects by itself and counts the message as "oversize".
  - Every received message goes through `decode_message`, which cannot raise: size, frame
    count, topic, strict bounded JSON (nesting depth, value count, finite numbers,
    integers within +-2**53), envelope keys and types, version, the body's
    ``from_record``; a bad one is dropped and counted by reason in `BridgeStats.dropped`.
  - Failed handshakes (CURVE keys missing or wrong) are seen by a socket monitor on both
    sides, logged, and counted (`BridgeStats.auth_failures`, `Publisher.auth_failures`).
  - Send and receive queues are bounded (high-water marks): a slow subscriber loses old
    messages instead of growing memory.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import logging
import math
import time
from collections import Counter, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import BridgeError, ConfigError, choices
from handbridge.io.bridge_messages import (
    BRIDGE_VERSION,
    DROP_REASONS,
    KIND_TYPES,
    KINDS,
    MAX_BYTES,
    TOPIC_PREFIX,
    BridgeMessage,
    Decoder,
    Dropped,
    MessageLimits,
    decode_message,
    encode_message,
)
from handbridge.serial import record_decoder

log = logging.getLogger(__name__)

DEFAULT_PORT = 5556
DEFAULT_ENDPOINT = f"tcp://127.0.0.1:{DEFAULT_PORT}"
TRANSPORTS: tuple[str, ...] = ("tcp", "ipc", "inproc")
SUBSCRIPTION_MAX_BYTES = 4096
"""Cap on one message a publisher receives (a subscription: a topic prefix) [bytes]; a peer
sending more is disconnected by libzmq (no 50 MB subscription frames)."""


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
    if not isinstance(url, str):
        raise BridgeError(f"endpoint must be a string like {DEFAULT_ENDPOINT}, got {url!r:.40}")
    try:
        parts = urlsplit(url)
    except ValueError as exc:
        raise BridgeError(
            f"endpoint {url!r} is not a URL ({exc}); e.g. {DEFAULT_ENDPOINT}"
        ) from None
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
    if root.exists() and not root.is_dir():
        raise BridgeError(f"{str(root)!r} is a file; give a folder for the keys")
    if server.exists() or client.exists():
        raise BridgeError(f"{str(root)!r} already holds keys; refusing to overwrite them")
    try:
        (server / "authorized").mkdir(parents=True)
        client.mkdir(parents=True)
        zmq.auth.create_certificates(server, "server")
        zmq.auth.create_certificates(client, "client")
        shutil.copy(server / "server.key", client / "server.key")
        shutil.copy(client / "client.key", server / "authorized" / "client.key")
        (server / "server.key_secret").chmod(0o600)
        (client / "client.key_secret").chmod(0o600)
    except OSError as exc:
        raise BridgeError(f"cannot create keys in {str(root)!r}: {exc.strerror or exc}") from None
    return server, client


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class BridgeStats:
    """What a subscriber received so far."""

    received: int
    accepted: int
    dropped: dict[str, int]
    """Dropped messages by reason (`DROP_REASONS`); "oversize" also counts the messages
    over the cap that made libzmq drop the connection (the subscriber reconnects)."""
    latency_p50: float
    """Median latency of the last (up to 10000) accepted messages [s] (nan if none)."""
    latency_p95: float
    reconnects: int = 0
    """Times the subscriber reconnected after the publisher's connection was dropped."""
    auth_failures: dict[str, int] = field(default_factory=dict)
    """Failed handshakes with the publisher, by cause (see `HANDSHAKE_FAILURES`)."""

    @property
    def dropped_total(self) -> int:
        """All dropped messages."""
        return sum(self.dropped.values())


def _default_decoder(kind: str) -> Decoder | None:
    spec = KIND_TYPES[kind]
    if spec is None:
        return None
    return record_decoder(spec, f"{kind!r} messages", BridgeError)


# Handshake failures a socket monitor reports, as a person would want to read them.
HANDSHAKE_FAILURES: dict[str, str] = {
    "refused": "the publisher refused this client's key (not in its authorized/ folder)",
    "mechanism": "one side uses CURVE keys and the other none (give --keys on both sides)",
    "crypto": "CURVE decryption failed (the client holds another server public key)",
    "handshake": "the handshake failed (CURVE keys missing or wrong, or not a handbridge peer)",
}
"""Causes of a failed handshake (keys of `BridgeStats.auth_failures`) and what they mean."""


_RECONNECT_IVL_MS = 100
"""libzmq's reconnect interval of a subscriber [ms]."""
_RETRY_GRACE = 0.5
"""A dropped link libzmq has not retried within this [s] is one it will never retry."""


class _Monitor:
    """A libzmq socket monitor read without blocking: connection and handshake events."""

    def __init__(self, socket: Any):
        import zmq

        self._zmq = zmq
        self.socket = socket.get_monitor_socket(
            zmq.EVENT_CONNECTED
            | zmq.EVENT_DISCONNECTED
            | zmq.EVENT_CONNECT_RETRIED
            | zmq.EVENT_HANDSHAKE_SUCCEEDED
            | zmq.EVENT_HANDSHAKE_FAILED_AUTH
            | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
            | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
        )

    def events(self) -> list[tuple[str, int]]:
        """Events since the last call: (name, value) with names as in ``zmq.Event``."""
        from zmq.utils.monitor import recv_monitor_message

        zmq = self._zmq
        out: list[tuple[str, int]] = []
        while len(out) < 1000:
            try:
                event = recv_monitor_message(self.socket, flags=zmq.NOBLOCK)
            except zmq.Again:
                break
            except zmq.ZMQError:
                break
            try:
                name = zmq.Event(event["event"]).name or str(event["event"])
            except ValueError:
                name = str(event["event"])
            out.append((name, int(event["value"])))
        return out

    @staticmethod
    def failure(name: str, value: int) -> str | None:
        """The `HANDSHAKE_FAILURES` cause of an event, or None if it is not a failure."""
        import zmq

        if name == "HANDSHAKE_FAILED_AUTH":
            return "refused"
        if name == "HANDSHAKE_FAILED_PROTOCOL":
            if value == zmq.PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH:
                return "mechanism"
            if value == zmq.PROTOCOL_ERROR_ZMTP_CRYPTOGRAPHIC:
                return "crypto"
            return "handshake"
        if name == "HANDSHAKE_FAILED_NO_DETAIL":
            return "handshake"
        return None

    def close(self) -> None:
        self.socket.close(0)


class _Socket:
    """Context, socket, its monitor and authenticator; closed together."""

    def __init__(self, socket_type: int, endpoint: Endpoint):
        import zmq

        self.endpoint = endpoint
        self.context = zmq.Context()
        self.socket = self.context.socket(socket_type)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.monitor = _Monitor(self.socket)
        self.auth: Any = None

    def close(self) -> None:
        if self.auth is not None:
            self.auth.stop()
            self.auth = None
        with contextlib.suppress(Exception):  # already closed or never monitored
            self.socket.disable_monitor()
        self.monitor.close()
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


def _warn_auth(side: str, cause: str, n: int) -> None:
    level = logging.WARNING if n <= 3 or n % 100 == 0 else logging.DEBUG
    log.log(level, "bridge %s: a peer failed authentication (%d so far): %s", side, n,
            HANDSHAKE_FAILURES[cause])  # fmt: skip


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
            # What a publisher receives are subscriptions (topic prefixes): tiny.
            socket.setsockopt(zmq.MAXMSGSIZE, SUBSCRIPTION_MAX_BYTES)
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
        self._auth_failures: Counter[str] = Counter()
        self.subscribers = 0
        """Subscribers that completed the handshake so far."""

    @property
    def auth_failures(self) -> dict[str, int]:
        """Peers that failed the handshake, by cause (`HANDSHAKE_FAILURES`)."""
        self.poll_events()
        return dict(self._auth_failures)

    def poll_events(self) -> None:
        """Read the socket monitor: count handshakes, warn about failed ones."""
        if self._sock is None:
            return
        for name, value in self._sock.monitor.events():
            if name == "HANDSHAKE_SUCCEEDED":
                self.subscribers += 1
            cause = _Monitor.failure(name, value)
            if cause is not None:
                self._auth_failures[cause] += 1
                _warn_auth("publisher", cause, self._auth_failures[cause])

    def publish(self, kind: str, value: Any, t: float, seq: int) -> None:
        """Send a value (its ``to_record()``) or a record dict as a message of ``kind``."""
        import zmq

        body = value.to_record() if hasattr(value, "to_record") else value
        if not isinstance(body, Mapping):
            raise BridgeError(f"cannot publish {type(value).__name__}: not a record or value type")
        frames = encode_message(kind, body, t, seq)
        self.poll_events()
        try:
            self._sock.socket.send_multipart(frames, flags=zmq.NOBLOCK)
        except zmq.Again:  # the queue is full: drop (bounded memory), say so once in a while
            log.debug("bridge queue full; dropped a %s message", kind)
            return
        self.sent += 1

    def close(self) -> None:
        """Close the socket; idempotent."""
        if self._sock is not None:
            self.poll_events()
            self._sock.close()
            self._sock = None  # type: ignore[assignment]


class Subscriber(Closeable):
    """Receives, validates and decodes messages from a publisher.

    A message over ``max_bytes`` makes libzmq drop the connection; the subscriber then
    reconnects by itself and counts the message as "oversize" (libzmq alone would stay
    disconnected for good). Failed handshakes (CURVE keys missing or wrong) are counted in
    `BridgeStats.auth_failures` and logged.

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
        self.endpoint = parse_endpoint(endpoint)
        self.kinds = tuple(KINDS if kinds is None else kinds)
        unknown = [k for k in self.kinds if k not in KIND_TYPES]
        if unknown:
            raise BridgeError(f"message kinds {unknown} unknown; valid: {choices(KINDS)}")
        if not isinstance(max_bytes, int) or not 64 <= max_bytes <= 1 << 30:
            raise ConfigError(f"max_bytes must be an integer in [64, 2**30], got {max_bytes!r}")
        self._curve = curve = (
            CurveKeys.load(keys, "client") if isinstance(keys, str | Path) else keys
        )
        _check_exposure(self.endpoint, curve, "subscribe to")
        self.max_bytes = int(max_bytes)
        self.limits = MessageLimits(max_bytes=self.max_bytes)
        self._hwm = int(hwm)
        self._decoders: dict[str, Decoder | None] = {}
        for kind in self.kinds:
            if decoders is not None and kind in decoders:
                self._decoders[kind] = decoders[kind]
            else:
                self._decoders[kind] = _default_decoder(kind)
        self._sock = self._open()
        self._received = 0
        self._accepted = 0
        self._dropped: Counter[str] = Counter()
        self._auth_failures: Counter[str] = Counter()
        self._reconnects = 0
        self._dropped_link = False
        self._dropped_at = 0.0
        self._retried = False
        self._latencies: deque[float] = deque(maxlen=10_000)

    def _open(self) -> _Socket:
        import zmq

        sock = _Socket(zmq.SUB, self.endpoint)
        socket = sock.socket
        try:
            socket.setsockopt(zmq.RCVHWM, self._hwm)
            socket.setsockopt(zmq.RECONNECT_IVL, _RECONNECT_IVL_MS)
            # libzmq drops the connection of a peer sending a frame over this (we then
            # reconnect); a message between the cap and this is dropped and counted here
            # without losing the messages queued behind it.
            socket.setsockopt(zmq.MAXMSGSIZE, 2 * self.max_bytes)
            if self._curve is not None:
                socket.curve_secretkey = self._curve.secret
                socket.curve_publickey = self._curve.public
                socket.curve_serverkey = self._curve.server_public
            # Subscribe to the whole prefix so that malformed topics are seen and counted.
            socket.setsockopt(zmq.SUBSCRIBE, TOPIC_PREFIX.encode())
            socket.connect(self.endpoint.url)
        except zmq.ZMQError as exc:
            sock.close()
            raise BridgeError(f"cannot connect to {self.endpoint.url!r}: {exc}") from None
        return sock

    @property
    def auth_failures(self) -> dict[str, int]:
        """Failed handshakes with the publisher so far, by cause (`HANDSHAKE_FAILURES`)."""
        return dict(self._auth_failures)

    @property
    def accepted(self) -> int:
        """Valid messages received so far."""
        return self._accepted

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
            reconnects=self._reconnects,
            auth_failures=dict(self._auth_failures),
        )

    def _drop(self, reason: str, detail: str) -> None:
        self._dropped[reason] += 1
        n = self._dropped[reason]
        # The first few of each reason are warned about, then only every 1000th.
        level = logging.WARNING if n <= 3 or n % 1000 == 0 else logging.DEBUG
        log.log(level, "bridge: dropped a message (%s, %d so far): %s", reason, n, detail)

    def _poll_events(self) -> None:
        """Follow the connection: reconnect after a dropped link, count failed handshakes."""
        for name, value in self._sock.monitor.events():
            cause = _Monitor.failure(name, value)
            if cause is not None:
                self._auth_failures[cause] += 1
                _warn_auth("subscriber", cause, self._auth_failures[cause])
                self._dropped_link = False
            elif name == "DISCONNECTED":
                self._dropped_link = True
                self._dropped_at = time.monotonic()
                self._retried = False
            elif name == "CONNECT_RETRIED":
                self._retried = True
            elif name == "HANDSHAKE_SUCCEEDED" and self._dropped_link:
                # Back to a live publisher without libzmq retrying: it was our reconnect
                # after libzmq cut a message over MAXMSGSIZE (or a malformed frame).
                self._dropped_link = False
        if (
            self._dropped_link
            and not self._retried
            and not self._auth_failures
            and time.monotonic() - self._dropped_at > _RETRY_GRACE
        ):
            # libzmq does not reconnect after a protocol error (a message over
            # MAXMSGSIZE): do it here, and count the message. A publisher that went away
            # is retried by libzmq itself within its reconnect interval (CONNECT_RETRIED)
            # and left to it.
            self._reconnect()

    def _reconnect(self) -> None:
        import zmq

        socket = self._sock.socket
        with contextlib.suppress(zmq.ZMQError):  # libzmq may have forgotten the endpoint
            socket.disconnect(self.endpoint.url)
        try:
            socket.connect(self.endpoint.url)
        except zmq.ZMQError as exc:
            log.warning("bridge: cannot reconnect to %s: %s", self.endpoint.url, exc)
            return
        self._dropped_link = False
        self._reconnects += 1
        self._drop(
            "oversize", "libzmq dropped the connection (a message over the cap?); reconnected"
        )

    def receive(self, timeout: float = 1.0) -> BridgeMessage | None:
        """The next valid message, waiting up to ``timeout`` [s]; None if none came.

        Invalid messages met on the way are dropped and counted (`stats`).
        """
        import zmq

        deadline = time.monotonic() + max(0.0, timeout)
        socket = self._sock.socket
        while True:
            self._poll_events()
            remaining = deadline - time.monotonic()
            # Wake up at least every 50 ms to follow the connection's events.
            if not socket.poll(max(0, min(50, int(remaining * 1000))), zmq.POLLIN):
                if time.monotonic() >= deadline:
                    self._poll_events()
                    return None
                continue
            while True:
                try:
                    frames = socket.recv_multipart(flags=zmq.NOBLOCK)
                except zmq.Again:
                    break
                self._received += 1
                message = decode_message(frames, self._decoders, self.limits, time.time())
                if isinstance(message, Dropped):
                    self._drop(message.reason, message.detail)
                elif message is not None:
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
    "DROP_REASONS",
    "HANDSHAKE_FAILURES",
    "KINDS",
    "KIND_TYPES",
    "MAX_BYTES",
    "SUBSCRIPTION_MAX_BYTES",
    "TRANSPORTS",
    "BridgeMessage",
    "BridgeStats",
    "CurveKeys",
    "Dropped",
    "Endpoint",
    "MessageLimits",
    "Publisher",
    "Subscriber",
    "decode_message",
    "encode_message",
    "make_keys",
    "parse_endpoint",
]
