"""``handbridge teleop``: live cameras -> robot hand in simulation."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from handbridge.commands import loop_args
from handbridge.commands.capture import capture_config, image_option
from handbridge.outputs import check_output


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``teleop`` to the handbridge parser."""
    raw = argparse.RawDescriptionHelpFormatter

    t = sub.add_parser(
        "teleop",
        help="live cameras -> robot hand in simulation (viewer, or a video without display)",
        description=(
            "Tracks a hand with two cameras and drives the simulated robot hand live, with "
            "the teleoperation safety filter (hold on tracking loss, then ease to neutral; "
            "joint velocity limits). Shows mujoco.viewer when a display exists, else "
            "streams to a video file."
        ),
        epilog="example: handbridge teleop --camera 0,1 --rig calib/mine.yaml --record take1.mcap",
        formatter_class=raw,
    )
    loop_args.source_options(t)
    t.add_argument("--record", type=Path, default=None, help="also capture to this .mcap")
    image_option(t)
    t.add_argument("--video", type=Path, default=None, help="video when there is no viewer")
    t.add_argument("--viewer", choices=("auto", "on", "off"), default="auto")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    loop_args.loop_options(t, simulate=False)
    t.set_defaults(func=_teleop, base="floating")  # teleop moves the hand by default


def _teleop(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    loop_args.local_models()
    if loop_args.two_hands(args):
        from handbridge.commands.bimanual import teleop_pair

        return teleop_pair(args)
    from handbridge.io.capture import CaptureWriter
    from handbridge.io.sinks import CaptureSink
    from handbridge.io.video import DemoComposer, VideoSink
    from handbridge.io.viewer import ViewerSink, has_display
    from handbridge.pipeline import build_loop

    loop_args.check_frames(args.frames)
    if args.video is not None:
        check_output(args.video, "--video", suffixes=loop_args.VIDEO_SUFFIXES)
    if args.record is not None:
        check_output(args.record, "--record", suffixes=(".mcap",), overwrite=False)
    rig = loop_args.rig_from(args)
    source = loop_args.open_input(args, rig)
    try:
        loop_args.check_source_size(source, rig)
        loop = build_loop(loop_args.loop_config(args, simulate=True), rig)
    except BaseException:
        source.close()
        raise
    sinks: list[Any] = []
    viewer = args.viewer == "on" or (args.viewer == "auto" and has_display())
    try:
        if viewer:
            sinks.append(ViewerSink(loop.simulation, clutch=loop.wrist))
        else:
            video = args.video or Path("teleop.mp4")
            composer = DemoComposer(loop.rig, loop.ik, (480, 360), loop_args.robot_render(loop))
            sinks.append(VideoSink(video, composer, fps=30.0))
        if args.record is not None:
            sinks.append(
                CaptureSink(CaptureWriter(args.record, loop.metadata(), capture_config(args)))
            )
    except BaseException:
        for sink in sinks:
            sink.close()
        source.close()
        loop.close()
        raise
    report = loop_args.run_loop(args, loop, source, sinks, "teleop")
    loop_args.print_speed(report)
    if not viewer:
        print(f"wrote {args.video or 'teleop.mp4'}")
    if args.record is not None:
        print(f"captured {args.record}")
    if report.end_reason:
        print(f"source ended: {report.end_reason}")
    return 0
