"""The bridge against hostile peers: a decoder that cannot raise, size caps both ways,
reconnect after an oversized message, CURVE failures reported, a short load run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handbridge.io.bridge import (
    Dropped,
    MessageLimits,
    Publisher,
    Subscriber,
    decode_message,
    encode_message,
    make_keys,
)
from handbridge.io.bridge_messages import BridgeMessage, parse_json
from handbridge.retarget.command import RobotCommand

REPO = Path(__file__).resolve().parent.parent
NAMES = ("a", "b", "c", "d")
LIMITS = MessageLimits(max_bytes=1 << 16)


def _command(seq: int = 3) -> RobotCommand:
    return RobotCommand("test", NAMES, np.arange(4.0), np.zeros(2), 0.01, True, index=seq)


def _frames(**body_changes: Any) -> list[bytes]:
    body = dict(_command().to_record(), **body_changes)
    return encode_message("command", body, 0.1, 3)


def _decode(frames: list[bytes]) -> BridgeMessage | Dropped | None:
    return decode_message(
        frames, {"command": RobotCommand.from_record, "heartbeat": None}, LIMITS, time.time()
    )


def _reason(frames: list[bytes]) -> str:
    out = _decode(frames)
    assert isinstance(out, Dropped), out
    return out.reason


def test_a_valid_command_decodes_bit_exactly() -> None:
    out = _decode(_frames())
    assert isinstance(out, BridgeMessage)
    assert out.value.q.tobytes() == np.arange(4.0).tobytes() and out.value.joint_names == NAMES


def test_the_reported_killers_are_dropped_with_their_reason() -> None:
    topic, env = _frames()
    deep = b"[" * 5000 + b"]" * 5000
    heartbeat = b'{"v":1,"kind":"heartbeat","seq":1,"t":0,"sent":0,"body":{"x":' + deep + b"}}"
    assert len(heartbeat) < 11_000
    assert _reason([b"hb.heartbeat", heartbeat]) == "depth"
    assert _reason([topic, env.replace(b'"index":3', b'"index":1e999')]) == "number"
    assert _reason([topic, env.replace(b'"index":3', b'"index":' + b"9" * 5000)]) == "number"
    assert _reason([topic, env.replace(b'"t":', b'"t":Infinity,"x":')]) == "number"
    big = {"dtype": "float64", "shape": [2**70], "b64": ""}
    assert _reason(_frames(q=big)) == "number"
    huge = {"dtype": "float64", "shape": [2**30, 2**30], "b64": ""}
    assert _reason(_frames(q=huge)) == "body"
    assert _reason(_frames(joint_names=[[n] for n in NAMES])) == "body"
    assert _reason(_frames(flags=[{"x": 1}])) == "body"
    assert _reason(_frames(index=True)) == "body"
    assert _reason(_frames(success="yes")) == "body"
    assert _reason(_frames(robot=7)) == "body"
    assert _reason(_frames(q={"dtype": "int64", "shape": [4], "b64": "A" * 44})) == "body"
    assert _reason([topic, b"\xff\xfe" + env]) == "json"
    assert _reason([topic, env, b""]) == "frames"
    assert _reason([topic, b" " * (LIMITS.max_bytes + 1)]) == "oversize"


def test_too_many_values_are_refused() -> None:
    env = json.dumps({"x": [0] * 200_000}).encode()
    out = parse_json(env, LIMITS)
    assert isinstance(out, Dropped) and out.reason == "depth"


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=4))
def test_arbitrary_frames_never_raise(frames: list[bytes]) -> None:
    out = _decode(frames)
    assert out is None or isinstance(out, Dropped | BridgeMessage)
    out = _decode([b"hb.command", *frames[:1]])
    assert out is None or isinstance(out, Dropped)


_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=30,
)
_RECORD_KEYS = ("robot", "joint_names", "q", "tip_errors", "min_distance", "success", "held",
                "time", "index", "penetration", "flags")  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(_RECORD_KEYS), _JSON)
def test_any_field_replaced_by_any_json_never_raises(key: str, value: Any) -> None:
    body = _command().to_record()
    body[key] = value
    envelope = json.loads(_frames()[1])
    envelope["body"] = body
    text = json.dumps(envelope).encode()  # may hold NaN/Infinity: must be refused, not fail
    out = _decode([b"hb.command", text])
    assert isinstance(out, Dropped | BridgeMessage)
    if isinstance(out, BridgeMessage):  # what passes is a well-formed command
        cmd = out.value
        assert all(isinstance(n, str) for n in cmd.joint_names)
        assert cmd.q.shape == (len(cmd.joint_names),) and isinstance(cmd.index, int)


@settings(max_examples=200, deadline=None)
@given(_JSON)
def test_any_envelope_never_raises(value: Any) -> None:
    out = _decode([b"hb.command", json.dumps(value).encode()])
    assert isinstance(out, Dropped)


def _raw_pub() -> tuple[Any, Any, str]:
    import zmq

    ctx = zmq.Context()
    raw = ctx.socket(zmq.PUB)
    raw.setsockopt(zmq.LINGER, 0)
    port = raw.bind_to_random_port("tcp://127.0.0.1")
    return ctx, raw, f"tcp://127.0.0.1:{port}"


def _wait(sub: Subscriber, send: Any, timeout: float = 5.0) -> BridgeMessage | None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        send()
        message = sub.receive(timeout=0.05)
        if message is not None:
            return message
    return None


def test_an_oversized_message_does_not_disconnect_for_good() -> None:
    ctx, raw, url = _raw_pub()
    good = _frames()
    try:
        with Subscriber(url, kinds=("command",), max_bytes=4096) as sub:
            assert _wait(sub, lambda: raw.send_multipart(good)) is not None
            raw.send_multipart([b"hb.command", b"x" * 100_000])  # > 2x the cap: libzmq cuts
            time.sleep(0.3)
            got = _wait(sub, lambda: raw.send_multipart(good))
            assert got is not None, "commands after an oversized message must still arrive"
            stats = sub.stats
            assert stats.reconnects == 1 and stats.dropped.get("oversize") == 1
    finally:
        raw.close(0)
        ctx.term()


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


_ATTACKER = """
import os, sys, time, zmq
ctx = zmq.Context()
for _ in range(4):
    s = ctx.socket(zmq.XSUB)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(sys.argv[1])
    s.send(b"\\x01" + b"x" * (50 << 20))  # a 50 MB subscription
time.sleep(3)
os._exit(0)  # libzmq may crash tearing down a context with such frames queued
"""


def test_large_subscription_frames_cannot_blow_up_a_publisher() -> None:
    with Publisher("tcp://127.0.0.1:0") as pub:
        before = _rss_mb(os.getpid())
        attacker = subprocess.Popen([sys.executable, "-c", _ATTACKER, pub.url])
        try:
            end = time.monotonic() + 3.5
            while time.monotonic() < end:  # the publisher keeps publishing meanwhile
                pub.publish("command", _command(), 0.0, 1)
                time.sleep(0.05)
        finally:
            attacker.kill()
            attacker.wait(timeout=10)
        # The 4 x 50 MB frames were refused as they arrived, not buffered.
        assert _rss_mb(os.getpid()) - before < 40
        with Subscriber(pub.url, kinds=("command",)) as sub:
            got = _wait(sub, lambda: pub.publish("command", _command(), 0.0, 1))
            assert got is not None, "a real subscriber is still served"


def test_curve_failures_are_reported_by_both_sides(tmp_path: Path) -> None:
    server, client = make_keys(tmp_path / "keys")
    _, other_client = make_keys(tmp_path / "other")
    (other_client / "server.key").write_bytes((client / "server.key").read_bytes())
    with Publisher("tcp://127.0.0.1:0", keys=server) as pub:
        with Subscriber(pub.url, kinds=("command",)) as sub:  # no keys at all
            assert _wait(sub, lambda: pub.publish("command", _command(), 0, 1), 1.0) is None
            # libzmq reports a keyless client either as a mechanism mismatch or as a
            # failed handshake, depending on where in the handshake it notices.
            seen = sub.stats.auth_failures
            assert seen.get("mechanism", 0) + seen.get("handshake", 0) >= 1, seen
        with Subscriber(pub.url, kinds=("command",), keys=other_client) as sub:  # unknown key
            assert _wait(sub, lambda: pub.publish("command", _command(), 0, 1), 1.0) is None
            assert sub.stats.auth_failures.get("refused", 0) >= 1
        with Subscriber(pub.url, kinds=("command",), keys=client) as sub:  # the right keys
            assert _wait(sub, lambda: pub.publish("command", _command(), 0, 1)) is not None
            assert not sub.stats.auth_failures
        failures = pub.auth_failures
        # Both strangers are seen by the publisher too (the keyless one's cause depends on
        # where libzmq notices the mismatch).
        assert sum(failures.values()) >= 2 and failures.get("refused", 0) >= 1


def _cli(argv: list[str]) -> tuple[int, str]:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    done = subprocess.run(
        [sys.executable, "-m", "handbridge", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )
    return done.returncode, done.stderr


def test_sim_with_wrong_keys_fails_with_one_line(tmp_path: Path) -> None:
    server, _ = make_keys(tmp_path / "keys")
    with Publisher("tcp://127.0.0.1:0", keys=server) as pub:
        stop = threading.Event()

        def beat() -> None:
            while not stop.is_set():
                pub.publish("heartbeat", {}, 0.0, 0)
                time.sleep(0.05)

        thread = threading.Thread(target=beat, daemon=True)
        thread.start()
        try:
            code, err = _cli(["sim", "--connect", pub.url, "--idle", "20"])
        finally:
            stop.set()
            thread.join(timeout=5)
    assert code == 1, err
    assert "Traceback" not in err
    assert "authentication with tcp://127.0.0.1" in err and "CURVE keys" in err


@pytest.mark.parametrize("idle", ["nan", "inf", "-1", "0"])
def test_sim_refuses_a_bad_idle(idle: str, capsys: pytest.CaptureFixture[str]) -> None:
    from handbridge.cli import main

    assert main(["sim", "--connect", "tcp://127.0.0.1:9", "--idle", idle]) == 1
    assert "--idle must be" in capsys.readouterr().err


def test_short_load_run_over_loopback() -> None:
    done = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "bench_bridge_load.py"), "--seconds", "2.5",
         "--json"],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )  # fmt: skip
    result = json.loads(done.stdout.strip().splitlines()[-1])
    # The rate target (>= 1000/s) is the benchmark's (30 s); a test on a shared machine
    # checks the counts, with a floor on the rate.
    assert result["rate_per_s"] >= 300, result
    assert result["applied"] == result["valid_sent"] > 600, result
    assert result["dropped"] == result["malformed_sent"], result
    assert result["ok"] and done.returncode == 0
