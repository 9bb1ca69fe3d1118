"""The network bridge from the command line: ``serve`` publishes, ``sim`` follows."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from handbridge.commands import loop_args
from handbridge.commands.options import (
    CommandHelp,
    add_command,
    json_option,
    report_options,
    robot_option,
    side_option,
)
from handbridge.commands.output import print_result
from handbridge.errors import ConfigError, RecordingError
from handbridge.outputs import check_output

SERVE_HELP = CommandHelp(
    help="track and publish poses and robot commands over ZeroMQ",
    description=(
        "Runs tracking and retargeting on a source and publishes poses and commands "
        "(versioned JSON messages) on a ZeroMQ PUB socket. Binds to loopback unless "
        "told otherwise; any other address needs CURVE keys (--make-keys) or it refuses."
    ),
    epilog="example: handbridge serve --synthetic waving --bind tcp://127.0.0.1:5556",
)
"""What `handbridge serve --help` says."""

SIM_HELP = CommandHelp(
    help="simulate a robot hand driven by commands from `handbridge serve`",
    description=(
        "Subscribes to a `handbridge serve` and drives the MuJoCo simulation with every "
        "valid command; malformed messages are dropped and counted. Prints latency and "
        "drop statistics."
    ),
    epilog="example: handbridge sim --connect tcp://127.0.0.1:5556 --robot allegro",
)
"""What `handbridge sim --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``serve`` and ``sim`` to the handbridge parser."""
    s = add_command(sub, "serve", _serve, SERVE_HELP)
    loop_args.source_options(s)
    s.add_argument("--bind", default=None, help="endpoint (default tcp://127.0.0.1:5556)")
    s.add_argument("--port", type=int, default=None, help="port on 127.0.0.1 (shortcut)")
    s.add_argument("--keys", type=Path, default=None, help="CURVE server key folder")
    s.add_argument("--make-keys", type=Path, default=None, help="create a key set and exit")
    s.add_argument("--wait", type=float, default=0.5, help="seconds to let subscribers join")
    s.add_argument("--realtime", action="store_true", help="pace frames at the source's rate")
    report_options(s)
    loop_args.loop_options(s, simulate=False)

    m = add_command(sub, "sim", _sim, SIM_HELP)
    m.add_argument("--connect", required=True, help="publisher endpoint, tcp://HOST:PORT")
    robot_option(m, "robot (must match the server's)")
    side_option(m)
    m.add_argument(
        "--hands",
        type=int,
        default=1,
        help="1 (default) or 2: follow a `serve --hands 2` with a pair of robot hands "
        "(--robot the right, --robot-left the left)",
    )
    m.add_argument("--robot-left", default=None, help="with --hands 2: the left hand's robot")
    m.add_argument("--scene", default="empty", help="simulation scene")
    m.add_argument("--keys", type=Path, default=None, help="CURVE client key folder")
    m.add_argument("--frames", type=int, default=None, help="stop after this many commands")
    m.add_argument("--idle", type=float, default=5.0, help="stop after this long without data")
    m.add_argument(
        "--wait",
        type=float,
        default=60.0,
        help="seconds to wait for the publisher's first message (a `serve` still starting "
        "says nothing while it loads its models); --idle counts from then on",
    )
    m.add_argument("--video", type=Path, default=None, help="render the robot to a video")
    json_option(m)


def _serve(args: argparse.Namespace) -> int:
    from handbridge.io.bridge import DEFAULT_ENDPOINT, Publisher, make_keys

    pair = loop_args.two_hands(args)
    if args.make_keys is not None:
        server, client = make_keys(args.make_keys)
        print(f"server keys: {server}  (serve --keys {server})")
        print(f"client keys: {client}  (sim --keys {client}; copy to the subscriber)")
        return 0
    loop_args.prepare_loop()
    from handbridge.io.sinks import PublisherSink
    from handbridge.io.sources import paced
    from handbridge.pipeline import build_loop
    from handbridge.remote import auth_failure_text

    loop_args.check_frames(args.frames)
    if args.bind and args.port is not None:
        raise ConfigError("give --bind or --port, not both")
    endpoint = args.bind or (
        f"tcp://127.0.0.1:{args.port}" if args.port is not None else DEFAULT_ENDPOINT
    )
    publisher = Publisher(endpoint, keys=args.keys)
    if pair:
        from handbridge.commands.bimanual import serve_pair

        return serve_pair(args, publisher)
    try:
        rig = loop_args.rig_from(args)
        source = loop_args.open_input(args, rig)
        loop_args.check_source_size(source, rig)
        loop = build_loop(loop_args.loop_config(args, simulate=False), rig)
    except BaseException:
        publisher.close()
        raise
    print(f"publishing on {publisher.url}" + (" (CURVE)" if publisher.curve else ""), flush=True)
    time.sleep(max(0.0, args.wait))
    frames: Any = (
        paced(source, args.fps or getattr(getattr(source, "config", None), "fps", 15.0))
        if args.realtime
        else source
    )
    report = loop_args.run_loop(args, loop, frames, [PublisherSink(publisher)], "serve")
    if hasattr(source, "close"):
        source.close()
    failures = publisher.auth_failures
    publisher.close()
    out = loop_args.report_json(report)
    out["sent"] = publisher.sent
    out["auth_failures"] = failures

    def text() -> None:
        loop_args.print_speed(report)
        print(f"published {publisher.sent} messages")

    print_result(args, out, text, indent=None)
    if failures:
        print(auth_failure_text("this publisher's subscribers", failures), file=sys.stderr)
    return 0


def _check_seconds(value: float, option: str, *, zero: bool) -> None:
    """Refuse a duration that is not finite, negative (zero too unless ``zero``), or over
    a day."""
    above_low = value >= 0 if zero else value > 0
    if not (math.isfinite(value) and above_low and value <= 86400):
        low = "[0" if zero else "(0"
        raise ConfigError(f"{option} must be a number of seconds in {low}, 86400], got {value}")


def _sim(args: argparse.Namespace) -> int:
    loop_args.prepare_loop()
    import numpy as np

    from handbridge.io.bridge import Subscriber
    from handbridge.remote import follow
    from handbridge.retarget.registry import config_for
    from handbridge.sim import HandSimulation

    loop_args.check_frames(args.frames)
    _check_seconds(args.idle, "--idle", zero=False)
    _check_seconds(args.wait, "--wait", zero=True)
    if args.video is not None:
        check_output(args.video, "--video", suffixes=loop_args.VIDEO_SUFFIXES)
    simulation: Any
    if loop_args.two_hands(args):
        from handbridge.remote_pair import PairFollower
        from handbridge.retarget.pair import pair_configs

        configs = pair_configs(args.robot, args.robot_left)
        scene = "table" if args.scene == "empty" else args.scene
        simulation = PairFollower(
            [c.build_robot() for c in configs], [c.name for c in configs], scene
        )
        config = configs[1]
        name = " + ".join(c.name for c in configs)
    else:
        config = config_for(args.robot, args.side)
        simulation = HandSimulation(config.build_robot(), args.scene)
        name = config.name
    writer = None
    subscriber = Subscriber(args.connect, kinds=("command", "heartbeat"), keys=args.keys)
    rejections: list[str] = []

    def on_reject(exc: Exception) -> None:
        if not rejections:
            print(f"rejected a command: {exc}", file=sys.stderr)
        rejections.append(str(exc))

    def on_step() -> None:
        if writer is not None:
            writer.write(np.ascontiguousarray(simulation.render(480, 360)[:, :, ::-1]))

    try:
        if args.video is not None:
            import cv2

            writer = cv2.VideoWriter(
                str(args.video), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (480, 360)
            )
            if not writer.isOpened():
                raise RecordingError(f"cannot write a video to {str(args.video)!r}")
        print(f"subscribed to {args.connect}; robot {name}", file=sys.stderr, flush=True)
        result = follow(
            subscriber,
            simulation,
            peer=args.connect,
            frames=args.frames,
            idle=args.idle,
            first_wait=args.wait,
            on_step=on_step,
            on_reject=on_reject,
        )
        if result.interrupted:
            print("stopped", file=sys.stderr)
        elif subscriber.stats.received == 0:
            print(
                f"no message from {args.connect} in {max(args.idle, args.wait):g} s: is "
                "`handbridge serve` running there? (--wait waits longer)",
                file=sys.stderr,
            )
    finally:
        stats = subscriber.stats
        subscriber.close()
        if writer is not None:
            writer.release()
        simulation.close()
    out = {
        "received": stats.received,
        "accepted": stats.accepted,
        "applied": result.applied,
        "rejected": result.rejected,
        "dropped": stats.dropped,
        "reconnects": stats.reconnects,
        "auth_failures": stats.auth_failures,
        "latency_p50_ms": stats.latency_p50 * 1e3,
        "latency_p95_ms": stats.latency_p95 * 1e3,
        "sim_step_median_ms": result.step_median * 1e3,
    }

    def text() -> None:
        print(
            f"applied {result.applied} commands ({stats.accepted} valid messages of "
            f"{stats.received})"
        )
        if result.rejected:
            print(f"rejected {result.rejected} commands the simulation cannot run (another robot?)")
        dropped = ", ".join(f"{k} {v}" for k, v in sorted(stats.dropped.items())) or "none"
        print(f"dropped: {dropped}")
        if stats.reconnects:
            print(f"reconnected {stats.reconnects} times (the publisher's link was dropped)")
        print(
            f"latency publish->receive: median {loop_args.ms(stats.latency_p50)} ms, "
            f"p95 {loop_args.ms(stats.latency_p95)} ms"
        )

    print_result(args, out, text, indent=None)
    return 0
