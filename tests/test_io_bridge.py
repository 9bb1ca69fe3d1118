"""Network bridge: loopback by default, CURVE or refuse, validation, two processes."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from handbridge.errors import BridgeError
from handbridge.io.bridge import (
    BRIDGE_VERSION,
    Publisher,
    Subscriber,
    encode_message,
    make_keys,
    parse_endpoint,
)
from handbridge.serial import array_from_record, array_to_record

REPO = Path(__file__).resolve().parent.parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _decode_q(body: dict[str, Any]) -> np.ndarray:
    q = array_from_record(body["q"])
    if q.shape != (4,):
        raise ValueError(f"q has shape {q.shape}")
    return q


DECODERS = {"command": _decode_q, "heartbeat": None}


def _drain(sub: Subscriber, pub: Publisher | None, send, want: int, timeout: float = 5.0) -> list:
    """Send until `want` messages came through (PUB/SUB drops until the join completes)."""
    got: list = []
    end = time.monotonic() + timeout
    while len(got) < want and time.monotonic() < end:
        send()
        message = sub.receive(timeout=0.02)
        while message is not None:
            got.append(message)
            message = sub.receive(timeout=0.0)
    return got


def test_endpoints_and_exposure_rules() -> None:
    assert parse_endpoint("tcp://127.0.0.1:5556").is_loopback
    assert parse_endpoint("tcp://localhost:1").is_loopback
    assert parse_endpoint("tcp://[::1]:1").is_loopback
    assert not parse_endpoint("tcp://0.0.0.0:1").is_loopback
    assert not parse_endpoint("tcp://*:5556").is_loopback
    assert not parse_endpoint("tcp://10.1.2.3:5556").is_loopback
    assert parse_endpoint("ipc:///tmp/x").is_loopback
    with pytest.raises(BridgeError, match=r"transport 'udp'; valid: 'inproc', 'ipc', 'tcp'"):
        parse_endpoint("udp://1.2.3.4:5")
    with pytest.raises(BridgeError, match="needs a host and a port"):
        parse_endpoint("tcp://127.0.0.1")
    with pytest.raises(BridgeError, match=r"refusing to publish on 'tcp://\*:.*without auth"):
        Publisher(f"tcp://*:{_free_port()}")
    with pytest.raises(BridgeError, match=r"refusing to subscribe to 'tcp://10\.0\.0\.9"):
        Subscriber("tcp://10.0.0.9:5556", decoders=DECODERS, kinds=DECODERS)


def test_port_in_use_is_a_clear_error() -> None:
    port = _free_port()
    with (
        Publisher(f"tcp://127.0.0.1:{port}"),
        pytest.raises(BridgeError, match=f"port {port} is in use"),
    ):
        Publisher(f"tcp://127.0.0.1:{port}")
    with socket.socket() as s:  # a port held by something else entirely
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(BridgeError, match="is in use"):
            Publisher(f"tcp://127.0.0.1:{s.getsockname()[1]}")


def test_round_trip_and_latency() -> None:
    with (
        Publisher("tcp://127.0.0.1:0") as pub,
        Subscriber(pub.url, kinds=DECODERS, decoders=DECODERS) as sub,
    ):
        q = np.array([0.1, -0.2, 0.3, 1e-17])
        got = _drain(sub, pub, lambda: pub.publish("command", {"q": array_to_record(q)}, 1.5, 7), 3)
        assert len(got) >= 3
        m = got[0]
        assert m.kind == "command" and m.seq == 7 and m.t == 1.5
        assert np.array_equal(m.value, q)  # bit-exact
        assert 0 <= m.latency < 1.0
        stats = sub.stats
        assert stats.accepted >= 3 and stats.dropped_total == 0 and stats.latency_p95 < 1.0


def test_malformed_messages_are_dropped_and_counted() -> None:
    import zmq

    port = _free_port()
    ctx = zmq.Context()
    raw = ctx.socket(zmq.PUB)
    raw.setsockopt(zmq.LINGER, 0)
    raw.bind(f"tcp://127.0.0.1:{port}")
    good = encode_message("command", {"q": array_to_record(np.zeros(4))}, 0.0, 1)
    envelope = json.loads(good[1])
    bad: dict[str, list[bytes]] = {
        "oversize": [b"hb.command", b"x" * 5000],
        "frames": [b"hb.command"],
        "topic": [b"hb.nonsense", good[1]],
        "json": [b"hb.command", b"{oops"],
        "envelope": [b"hb.command", json.dumps(dict(envelope, extra=1)).encode()],
        "version": [b"hb.command", json.dumps(dict(envelope, v=BRIDGE_VERSION + 1)).encode()],
        "kind": [b"hb.command", json.dumps(dict(envelope, kind="heartbeat")).encode()],
        "body": [
            b"hb.command",
            json.dumps(dict(envelope, body={"q": array_to_record(np.zeros(3))})).encode(),
        ],
    }
    try:
        with Subscriber(
            f"tcp://127.0.0.1:{port}", kinds=DECODERS, decoders=DECODERS, max_bytes=4096
        ) as sub:
            # Wait for the subscription to arrive with good messages first.
            assert _drain(sub, None, lambda: raw.send_multipart(good), 1)
            for frames in bad.values():
                raw.send_multipart(frames)
            raw.send_multipart(good)
            got = []
            end = time.monotonic() + 3
            while not got and time.monotonic() < end:
                m = sub.receive(timeout=0.1)
                if m is not None:
                    got.append(m)
            assert got, "the good message after the bad ones still arrives"
            dropped = sub.stats.dropped
            for reason in bad:
                assert dropped.get(reason) == 1, (reason, dropped)
    finally:
        raw.close(0)
        ctx.term()


def test_curve_keys_authenticate_peers(tmp_path: Path) -> None:
    server_keys, client_keys = make_keys(tmp_path / "keys")
    with pytest.raises(BridgeError, match="already holds keys"):
        make_keys(tmp_path / "keys")
    with pytest.raises(BridgeError, match="no server secret key"):
        Publisher(f"tcp://0.0.0.0:{_free_port()}", keys=client_keys)
    port = _free_port()
    # Bound to all interfaces: allowed only because keys are given.
    with Publisher(f"tcp://0.0.0.0:{port}", keys=server_keys) as pub:
        assert pub.curve
        url = f"tcp://127.0.0.1:{port}"
        with Subscriber(url, kinds=DECODERS, decoders=DECODERS, keys=client_keys) as sub:
            q = {"q": array_to_record(np.ones(4))}
            assert _drain(sub, pub, lambda: pub.publish("command", q, 0.0, 0), 2)
        # A client with keys the server does not know receives nothing.
        stranger, _ = make_keys(tmp_path / "other")
        _, stranger_client = stranger, tmp_path / "other" / "client"
        (stranger_client / "server.key").write_bytes((client_keys / "server.key").read_bytes())
        with Subscriber(url, kinds=DECODERS, decoders=DECODERS, keys=stranger_client) as sub:
            assert not _drain(sub, pub, lambda: pub.publish("command", q, 0.0, 0), 1, timeout=1.0)
        # And a client without keys neither.
        with Subscriber(url, kinds=DECODERS, decoders=DECODERS) as sub:
            assert not _drain(sub, pub, lambda: pub.publish("command", q, 0.0, 0), 1, timeout=1.0)


_PUBLISHER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from handbridge.io.bridge import Publisher
    from handbridge.serial import array_to_record
    with Publisher(sys.argv[1]) as pub:
        print("ready", flush=True)
        for i in range(400):
            pub.publish("command", {"q": array_to_record(np.full(4, float(i)))}, i / 100, i)
            time.sleep(0.005)
    """
)


def test_two_processes_over_loopback() -> None:
    url = f"tcp://127.0.0.1:{_free_port()}"
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", _PUBLISHER, url], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        with Subscriber(url, kinds=DECODERS, decoders=DECODERS) as sub:
            got = []
            end = time.monotonic() + 10
            while len(got) < 50 and time.monotonic() < end:
                m = sub.receive(timeout=0.5)
                if m is not None:
                    got.append(m)
            assert len(got) >= 50
            seqs = [m.seq for m in got]
            assert seqs == sorted(seqs)
            assert all(np.array_equal(m.value, np.full(4, float(m.seq))) for m in got)
            assert sub.stats.latency_p95 < 0.5
    finally:
        proc.kill()
        proc.wait(timeout=10)
