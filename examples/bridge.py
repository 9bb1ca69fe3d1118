"""Tracker and simulator in two processes, linked by the ZeroMQ bridge.

This process tracks a synthetic sequence and publishes robot commands on loopback; a
child process subscribes and drives the MuJoCo simulation, then prints how many commands
it applied and the publish -> receive latency.

    python examples/bridge.py --frames 60
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time

from handbridge.glbackend import select_gl_backend
from handbridge.pipeline import use_checkout_models


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args()

    select_gl_backend()
    use_checkout_models()  # ../shared/menagerie when MENAGERIE_ROOT is unset
    from handbridge.io.bridge import Publisher
    from handbridge.io.sinks import PublisherSink
    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.render.source import SyntheticSource

    url = f"tcp://127.0.0.1:{free_port()}"
    publisher = Publisher(url)  # loopback: no keys needed
    n = max(1, args.frames // 2)
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "handbridge",
            "sim",
            "--connect",
            url,
            "--frames",
            str(n),
            "--idle",
            "20",
        ],
    )
    loop = build_loop(LoopConfig(simulate=False))
    source = SyntheticSource(rig=loop.rig, sequence="waving", frames=args.frames, masks=False)
    time.sleep(2.0)  # let the subscriber join (PUB/SUB drops messages before that)
    period = 1.0 / source.config.fps
    for _ in loop.pipeline(source, [PublisherSink(publisher)]).run():
        time.sleep(period)  # a live source's pace
    loop.close()
    code = child.wait(timeout=60)
    print(f"published {publisher.sent} messages; simulator exited with {code}")
    sys.exit(code)


if __name__ == "__main__":
    main()
