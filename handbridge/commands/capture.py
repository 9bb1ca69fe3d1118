"""Captures from the command line: ``record``, ``replay`` and ``export``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from handbridge.commands import loop_args
from handbridge.commands.options import (
    CommandHelp,
    add_command,
    json_option,
    out_option,
    quiet_option,
    report_options,
)
from handbridge.commands.output import print_result
from handbridge.errors import ConfigError, RecordingError
from handbridge.outputs import check_output

RECORD_HELP = CommandHelp(
    help="capture a run to MCAP (images, observations, poses, commands, sim state)",
    description=(
        "Runs the loop on a source and records everything to an MCAP capture with "
        "JSON-schema channels, flushed in chunks so a killed capture keeps what was "
        "flushed. Lossless images (zstd, the default, or png) let `handbridge replay` "
        "reproduce the commands bit for bit."
    ),
    epilog=(
        "examples: handbridge record --synthetic pinch_grasp --frames 60 --out pinch.mcap\n"
        "  handbridge record --hands 2 --synthetic handover --frames 60 --out pair.mcap"
    ),
)
"""What `handbridge record --help` says."""

REPLAY_HELP = CommandHelp(
    help="replay a capture: re-run the loop on its images and compare the commands",
    description=(
        "Rebuilds the recorded loop (robot, method, safety, rig) and runs it on the "
        "capture's images; every robot command must equal the recorded one bit for bit "
        "(lossless zstd/png captures). Captures without images replay their commands into "
        "the simulation and compare the simulated states."
    ),
    epilog="example: handbridge replay pinch.mcap --video replay.mp4",
)
"""What `handbridge replay --help` says."""

EXPORT_HELP = CommandHelp(
    help="captures -> a LeRobot v3 dataset or robomimic-style HDF5 (actions = joint targets)",
    description=(
        "robomimic (the default): one HDF5 group per capture (data/demo_N) with actions "
        "(robot joint targets [rad]), obs (human wrist pose, joint angles, fingertips), "
        "timestamps, and the robot's joint names, limits and MJCF model.\n"
        "lerobot: a LeRobot dataset v3.0 folder, one episode per capture: parquet data "
        "(observation.state = human hand pose and fingertips, action = robot joint "
        "targets), both cameras as MP4 videos, meta/info.json, stats, tasks, episodes; "
        "--append adds episodes to an existing dataset of the same robot."
    ),
    epilog=(
        "examples:\n"
        "  handbridge export take1.mcap take2.mcap --out demos.hdf5\n"
        "  handbridge export take*.mcap --format lerobot --out demos_lerobot\n"
        "  handbridge export take3.mcap --format lerobot --append --out demos_lerobot"
    ),
)
"""What `handbridge export --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``record``, ``replay`` and ``export`` to the handbridge parser."""
    r = add_command(sub, "record", _record, RECORD_HELP)
    loop_args.source_options(r)
    out_option(r, "capture file (.mcap)")
    image_option(r)
    r.add_argument("--overwrite", action="store_true", help="replace an existing capture")
    quiet_option(r)
    loop_args.loop_options(r)

    rp = add_command(sub, "replay", _replay, REPLAY_HELP)
    rp.add_argument("capture", type=Path, help="capture file (.mcap)")
    rp.add_argument("--video", type=Path, default=None, help="also write a video")
    rp.add_argument("--commands-only", action="store_true", help="skip re-tracking")
    report_options(rp, "print the result as JSON")

    e = add_command(sub, "export", _export, EXPORT_HELP)
    e.add_argument("captures", type=Path, nargs="+", help="capture files (.mcap)")
    e.add_argument(
        "--out", type=Path, required=True, help="dataset file (.hdf5) or folder (lerobot)"
    )
    e.add_argument("--format", choices=("robomimic", "lerobot"), default="robomimic")
    e.add_argument("--overwrite", action="store_true")
    e.add_argument("--append", action="store_true", help="lerobot: add to an existing dataset")
    e.add_argument("--task", default=None, help="lerobot: task description of the episodes")
    e.add_argument("--fps", type=int, default=None, help="lerobot: frames/s (default: captures')")
    e.add_argument("--no-videos", action="store_true", help="lerobot: no camera videos")
    json_option(e)


def image_option(p: argparse.ArgumentParser) -> None:
    """``--images``: how a capture encodes the camera images (`capture_config`)."""
    p.add_argument(
        "--images",
        choices=("zstd", "png", "jpeg", "none"),
        default="zstd",
        help="camera image encoding: zstd (lossless, fast), png (lossless), jpeg (lossy)",
    )


def capture_config(args: argparse.Namespace) -> Any:
    """The `CaptureConfig` of ``--images``."""
    from handbridge.io.capture import CaptureConfig

    fmt: Any = "zstd" if args.images == "none" else args.images  # argparse checked it
    return CaptureConfig(image_format=fmt, images=args.images != "none")


def _record(args: argparse.Namespace) -> int:
    loop_args.prepare_loop()
    if loop_args.two_hands(args):
        from handbridge.commands.bimanual import record_pair

        return record_pair(args)
    from handbridge.io.capture import CaptureReader, CaptureWriter
    from handbridge.io.sinks import CaptureSink
    from handbridge.pipeline import build_loop

    loop_args.check_frames(args.frames)
    if args.out.exists() and not args.overwrite:
        raise RecordingError(f"capture {str(args.out)!r} already exists; use --overwrite")
    check_output(args.out, "--out", suffixes=(".mcap",))
    rig = loop_args.rig_from(args)
    source = loop_args.open_input(args, rig)
    try:
        loop_args.check_source_size(source, rig)
        loop = build_loop(loop_args.loop_config(args), rig)
    except BaseException:
        source.close()
        raise
    config = capture_config(args)
    meta = loop.metadata()
    meta["source"] = (
        args.synthetic
        or ("fake-camera" if args.fake_camera else args.camera)
        or (" ".join(Path(i).name for i in args.inputs))
    )
    try:
        writer = CaptureWriter(args.out, meta, config, overwrite=args.overwrite)
    except BaseException:
        source.close()
        loop.close()
        raise
    report = loop_args.run_loop(args, loop, source, [CaptureSink(writer)], "record")
    summary = CaptureReader(args.out).summary
    print(f"captured {args.out}: {report.frames} frames, {summary.image_pairs} image pairs")
    for topic, n in sorted(summary.counts.items()):
        print(f"  {topic:<22} {n:>6}")
    if report.end_reason:
        print(f"source ended: {report.end_reason}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    loop_args.prepare_loop()
    from handbridge.io.capture import CaptureReader
    from handbridge.io.capture_pair import is_pair_capture

    if Path(args.capture).is_file() and is_pair_capture(CaptureReader(args.capture)):
        from handbridge.commands.bimanual import replay_pair_capture

        return replay_pair_capture(args)
    from handbridge.replay import replay_capture

    if args.video is not None:
        check_output(args.video, "--video", suffixes=loop_args.VIDEO_SUFFIXES)
    result = replay_capture(
        args.capture,
        video=args.video,
        commands_only=args.commands_only,
        progress=lambda frames, total: loop_args.progress(
            frames, total, "replay", args.quiet or args.json
        ),
    )

    def text() -> None:
        print(f"replay {args.capture}: {result.what}")
        print(
            f"  {result.matched}/{result.compared} reproduced bit-exactly"
            + ("" if result.exact else f"; max |diff| {result.max_abs_difference:.3g}")
        )
        if result.image_format == "jpeg":
            print("  note: JPEG captures are lossy; record with --images zstd to replay exactly")
        if result.truncated:
            print(f"  note: {result.truncated}")

    print_result(args, result.as_dict(), text)
    return 0 if result.exact else 1


def _export(args: argparse.Namespace) -> int:
    from handbridge.io.export import export_hdf5

    loop_args.local_models()
    from handbridge.io.capture import CaptureReader
    from handbridge.io.capture_pair import is_pair_capture

    pairs = [Path(c).is_file() and is_pair_capture(CaptureReader(c)) for c in args.captures]
    if any(pairs):
        if not all(pairs):
            raise RecordingError(
                "the captures mix one-hand and two-hand recordings; a dataset holds one kind"
            )
        from handbridge.commands.bimanual import export_pair

        return export_pair(args)
    if args.format == "lerobot":
        return _export_lerobot(args)
    for flag in ("append", "task", "fps", "no_videos"):
        if getattr(args, flag) not in (None, False):
            raise ConfigError(
                f"--{flag.replace('_', '-')} applies to --format lerobot, not robomimic"
            )
    check_output(args.out, "--out", suffixes=(".hdf5", ".h5"), overwrite=args.overwrite)
    summary = export_hdf5(args.captures, args.out, overwrite=args.overwrite)
    record = {
        "path": str(summary.path),
        "demos": summary.demos,
        "samples": summary.samples,
        "robot": summary.robot,
        "truncated": list(summary.truncated),
    }

    def text() -> None:
        print(
            f"wrote {summary.path}: {summary.demos} demos, {summary.samples} samples, "
            f"robot {summary.robot}"
        )
        for path in summary.truncated:
            print(f"  note: {path} was cut short; exported up to its last complete chunk")

    print_result(args, record, text, indent=None)
    return 0


def _export_lerobot(args: argparse.Namespace) -> int:
    from handbridge.io.lerobot import LeRobotConfig, export_lerobot

    check_output(args.out, "--out", folder=True)
    config = LeRobotConfig(fps=args.fps, task=args.task, videos=not args.no_videos)
    summary = export_lerobot(
        args.captures, args.out, append=args.append, overwrite=args.overwrite, config=config
    )
    result = {
        "path": str(summary.path),
        "format": "lerobot v3.0",
        "episodes_added": summary.episodes,
        "frames_added": summary.frames,
        "total_episodes": summary.total_episodes,
        "total_frames": summary.total_frames,
        "robot": summary.robot,
        "fps": summary.fps,
        "features": list(summary.features),
        "truncated": list(summary.truncated),
    }

    def text() -> None:
        verb = "appended to" if summary.appended else "wrote"
        print(
            f"{verb} {summary.path} (LeRobot v3.0): {summary.episodes} episodes, "
            f"{summary.frames} frames; now {summary.total_episodes} episodes, "
            f"{summary.total_frames} frames at {summary.fps} fps, robot {summary.robot}"
        )
        print(f"  features: {', '.join(summary.features)}")
        for path in summary.truncated:
            print(f"  note: {path} was cut short; exported up to its last complete chunk")

    print_result(args, result, text, indent=None)
    return 0
