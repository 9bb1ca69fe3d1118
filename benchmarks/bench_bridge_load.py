"""The bridge under load, on loopback, with malformed messages interleaved.

Plain script: ``python benchmarks/bench_bridge_load.py [--seconds 30] [--rate 1200]
[--bad-every 10] [--json]``.

A publisher process (a raw ZeroMQ PUB socket, so it can send anything) streams robot
commands at ``--rate`` messages/s to a `Subscriber` in this process over
``tcp://127.0.0.1``; every ``--bad-every``-th message is one of the malformed kinds below
(nesting 5,000 deep, ``1e999``, a shape ``[2**70]``, joint names as lists, NaN literal,
bad JSON, another version, a bad topic, an envelope with an extra key, a message over the
size cap). Every valid command is "applied": decoded into a `RobotCommand` whose q must
equal, bit for bit, the q the publisher sent for that sequence number.

Prints the achieved rate, the subscriber's resident set size every 5 s (flat while it keeps
up; a starved subscriber's backlog waits in libzmq's queue, bounded by its HWM, and the
messages still queued are printed beside it),
the valid commands sent / applied (must be equal) and the malformed messages sent /
counted per reason (must be equal). Exits 1 if any of these does not hold.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from handbridge.io.bridge import Subscriber  # noqa: E402

MAX_BYTES = 16_384
"""The subscriber's message cap in this benchmark [bytes]."""

_PUBLISHER = textwrap.dedent(
    r"""
    import json, sys, time
    import numpy as np
    import zmq
    from handbridge.io.bridge import encode_message
    from handbridge.retarget.command import RobotCommand
    seconds, rate = float(sys.argv[1]), float(sys.argv[2])
    bad_every, cap = int(sys.argv[3]), int(sys.argv[4])
    from handbridge.serial import array_to_record
    names = tuple(f"j{i}" for i in range(16))
    template = RobotCommand("bench", names, np.zeros(16), np.zeros(4), 0.01, True).to_record()
    def command(seq):
        q = np.sin(np.arange(16) + seq * 1e-3)
        body = dict(template, q=array_to_record(q), index=seq)
        return encode_message("command", body, seq / rate, seq)
    def bad(k, seq):
        topic, env = command(seq)
        e = json.loads(env)
        deep = ("[" * 5000 + "]" * 5000)
        def body(**change):
            return [topic, json.dumps(dict(e, body=dict(e["body"], **change))).encode()]
        beat = b'{"v":1,"kind":"heartbeat","seq":1,"t":0,"sent":0,"body":{"x":'
        shape = {"dtype": "float64", "shape": [2**70], "b64": ""}
        huge = {"dtype": "float64", "shape": [2**26, 2**26], "b64": ""}
        index = b'"index":%d' % seq
        kinds = [  # (what, the reason it must be counted under, frames)
            ("nested 5000 deep", "depth", lambda: [b"hb.heartbeat", beat + deep.encode() + b"}}"]),
            ("index 1e999", "number", lambda: [topic, env.replace(index, b'"index":1e999')]),
            ("shape [2**70]", "number", lambda: body(q=shape)),
            ("shape [2**26]*2", "body", lambda: body(q=huge)),
            ("joint names as lists", "body", lambda: body(joint_names=[[n] for n in names])),
            ("NaN literal", "number", lambda: [topic, env.replace(b'"t":', b'"t":NaN,"x":')]),
            ("cut JSON", "json", lambda: [topic, env[:-5]]),
            ("version 2", "version", lambda: [topic, json.dumps(dict(e, v=2)).encode()]),
            ("topic hb.bogus", "topic", lambda: [b"hb.bogus", env]),
            ("extra envelope key", "envelope", lambda: [topic, json.dumps(dict(e, x=1)).encode()]),
            ("over the cap", "oversize", lambda: [topic, env + b" " * cap]),
        ]
        _, reason, frames = kinds[k % len(kinds)]
        return reason, frames()
    ctx = zmq.Context()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    pub.setsockopt(zmq.SNDHWM, 100000)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    print(f"tcp://127.0.0.1:{port}", flush=True)
    while not sys.stdin.readline().startswith("go"):
        pass
    sent = {"valid": 0}
    start = time.perf_counter()
    seq = k = 0
    while time.perf_counter() - start < seconds:
        target = int((time.perf_counter() - start) * rate)
        while seq < target:
            if bad_every and seq % bad_every == bad_every - 1:
                reason, frames = bad(k, seq)
                k += 1
                sent[reason] = sent.get(reason, 0) + 1
            else:
                frames = command(seq)
                sent["valid"] += 1
            pub.send_multipart(frames)
            seq += 1
        time.sleep(0.002)
    elapsed = time.perf_counter() - start
    time.sleep(0.5)
    print(json.dumps({"sent": sent, "total": seq, "elapsed": elapsed}), flush=True)
    pub.close(0)
    ctx.term()
    """
)


def rss_mb() -> float:
    """Current resident set size [MiB] (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run(seconds: float, rate: float, bad_every: int) -> dict:
    """Run the load; returns the figures (see the module docstring)."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", _PUBLISHER, str(seconds), str(rate), str(bad_every), str(MAX_BYTES)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdin is not None and proc.stdout is not None
    names = tuple(f"j{i}" for i in range(16))
    applied = mismatched = 0
    rss: list[tuple[float, float]] = []
    behind: list[int] = []  # messages sent but not yet received at each RSS sample
    try:
        url = proc.stdout.readline().strip()
        with Subscriber(
            url, kinds=("command", "heartbeat"), max_bytes=MAX_BYTES, hwm=100_000
        ) as sub:
            time.sleep(0.3)  # let the subscription reach the publisher
            proc.stdin.write("go\n")
            proc.stdin.flush()
            start = time.monotonic()
            last_sample = -5.0
            idle_since = None
            while True:
                message = sub.receive(timeout=0.2)
                now = time.monotonic() - start
                if now - last_sample >= 5.0:
                    rss.append((now, rss_mb()))
                    behind.append(int(min(now, seconds) * rate) - sub.stats.received)
                    last_sample = now
                if message is None:
                    if now > seconds and (idle_since is None or now - idle_since > 1.0):
                        if idle_since is not None:
                            break
                        idle_since = now
                    continue
                idle_since = None
                if message.kind != "command":
                    continue
                value = message.value
                want = np.sin(np.arange(16) + message.seq * 1e-3)
                if value.joint_names == names and value.q.tobytes() == want.tobytes():
                    applied += 1
                else:
                    mismatched += 1
            stats = sub.stats
        report = json.loads(proc.stdout.readline())
    finally:
        proc.kill()
        proc.wait(timeout=10)
    rss.append((time.monotonic() - start, rss_mb()))
    sent = report["sent"]
    malformed_sent = {k: v for k, v in sent.items() if k != "valid"}
    return {
        "seconds": report["elapsed"],
        "messages": report["total"],
        "rate_per_s": report["total"] / report["elapsed"],
        "valid_sent": sent["valid"],
        "applied": applied,
        "mismatched": mismatched,
        "malformed_sent": malformed_sent,
        "dropped": stats.dropped,
        "reconnects": stats.reconnects,
        "received": stats.received,
        "rss_mb": [[round(t, 1), round(m, 1)] for t, m in rss],
        "rss_growth_mb": round(rss[-1][1] - rss[min(1, len(rss) - 1)][1], 1),
        "behind": behind,
        "ok": applied == sent["valid"] and mismatched == 0 and stats.dropped == malformed_sent,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--rate", type=float, default=1200.0, help="messages per second")
    parser.add_argument("--bad-every", type=int, default=10, help="every Nth is malformed")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(args.seconds, args.rate, args.bad_every)
    if args.json:
        print(json.dumps(result))
        return 0 if result["ok"] else 1
    print(
        f"{result['messages']} messages in {result['seconds']:.1f} s "
        f"({result['rate_per_s']:.0f}/s) over loopback"
    )
    print(
        f"valid commands: sent {result['valid_sent']}, applied {result['applied']}, "
        f"mismatched {result['mismatched']}"
    )
    print(f"{'malformed reason':<12} {'sent':>7} {'counted':>8}")
    for reason in sorted(set(result["malformed_sent"]) | set(result["dropped"])):
        print(
            f"{reason:<12} {result['malformed_sent'].get(reason, 0):>7} "
            f"{result['dropped'].get(reason, 0):>8}"
        )
    print(f"reconnects: {result['reconnects']}")
    print(
        "subscriber RSS [MiB] over time [s]: "
        + ", ".join(f"{t:.0f}s {m:.1f}" for t, m in result["rss_mb"])
    )
    print(
        "messages queued, not yet received, at those times: "
        + ", ".join(map(str, result["behind"]))
    )
    print(f"RSS growth after the first sample: {result['rss_growth_mb']:+.1f} MiB")
    print("(a subscriber that falls behind holds the backlog in libzmq's queue, up to its HWM)")
    print("OK" if result["ok"] else "FAILED: counts differ")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
