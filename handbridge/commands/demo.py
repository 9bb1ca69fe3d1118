"""``handbridge demo``: the synthetic closed loop, scored against the ground truth."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

from handbridge.commands import loop_args
from handbridge.commands.options import CommandHelp, add_command, report_options, seed_option
from handbridge.commands.output import print_result
from handbridge.errors import ConfigError, RecordingError
from handbridge.outputs import check_output

DEMO_HELP = CommandHelp(
    help="the synthetic closed loop: render, track, IK, retarget, simulate; demo.mp4",
    description=(
        "Renders a synthetic stereo sequence, tracks the hand, solves the human IK, "
        "retargets onto a robot hand and simulates it. Writes a video with both camera "
        "images (contour, fingertip and epipolar overlays), the recovered skeleton and "
        "the simulated robot, and prints accuracy against ground truth and speed per "
        "stage. No arguments needed."
    ),
    epilog=(
        "examples:\n  handbridge demo --sequence pinch_grasp --robot allegro --method icp\n"
        "  handbridge demo --sequence pick_and_lift --object mug --robot shadow --json\n"
        "  handbridge demo --hands 2 --sequence handover --robot shadow --robot-left allegro"
    ),
)
"""What `handbridge demo --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``demo`` to the handbridge parser."""
    p = add_command(sub, "demo", _demo, DEMO_HELP)
    p.add_argument(
        "--sequence", default="waving", help="synthetic sequence (waving, pinch_grasp, ...)"
    )
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        help=f"frames to render (default {loop_args.DEMO_FRAMES}; pick_and_lift: the whole 9 s)",
    )
    p.add_argument(
        "--object",
        choices=("cube", "cylinder", "sphere", "mug"),
        default=None,
        help="the object of --sequence pick_and_lift (on the table of the robot's scene)",
    )
    p.add_argument("--with-object", action="store_true", help="the sequence's object variant")
    seed_option(p, "seed of the synthetic sequence")
    p.add_argument("--out", type=Path, default=Path("demo.mp4"), help="video to write")
    p.add_argument("--panel", default="480x360", help="size of each of the 4 video panels")
    p.add_argument("--no-video", action="store_true", help="do not write the video")
    report_options(p, "print the results as JSON")
    loop_args.loop_options(p, simulate=False)


def _panel(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--panel {text!r} must be WIDTHxHEIGHT, e.g. 480x360") from None
    return w, h


def _demo(args: argparse.Namespace) -> int:
    loop_args.prepare_loop()
    if loop_args.two_hands(args):
        from handbridge.commands.bimanual import demo_pair

        return demo_pair(args)
    from handbridge.io.sinks import TruthScorer
    from handbridge.io.video import DemoComposer, VideoSink, count_video_frames
    from handbridge.pipeline import build_loop
    from handbridge.render.pick import PICK_PERIOD
    from handbridge.scenarios import object_start, pick_setup, place_robot

    pick = pick_setup(args.sequence, args.object, args.robot, args.side, args.workspace_scale)
    fps = 15.0
    if args.frames is None:
        args.frames = loop_args.DEMO_FRAMES if pick is None else math.ceil(PICK_PERIOD * fps)
    loop_args.check_frames(args.frames)
    if not args.no_video:
        check_output(args.out, "--out", suffixes=loop_args.VIDEO_SUFFIXES)
    start = time.perf_counter()
    panel = _panel(args.panel)
    config = loop_args.loop_config(args, simulate=True)
    if pick is not None:
        args.scene = pick.scene
        config = loop_args.loop_config(args, simulate=True)
    source = loop_args.synthetic(
        args, None, args.sequence, args.frames, None if pick is None else pick.script
    )
    if pick is not None:
        wrist = dataclasses.replace(config.wrist, workspace=pick.workspace)
        config = dataclasses.replace(
            config,
            wrist=wrist,
            object_pose=object_start(source, pick.workspace),
            frame_time=1.0 / source.config.fps,
        )
    try:
        loop = build_loop(config, source.rig)
    except BaseException:
        source.close()
        raise
    picks = None
    try:
        if pick is not None:
            place_robot(loop, source)
        scorer = TruthScorer(loop.ik)
        sinks: list[Any] = [scorer]
        if pick is not None and loop.wrist is not None:
            from handbridge.sim.pick import PickScorer

            picks = PickScorer(loop.simulation, loop.wrist.mapper)
            sinks.append(picks)
        video = None
        if not args.no_video:
            composer = DemoComposer(loop.rig, loop.ik, panel, loop_args.robot_render(loop))
            video = VideoSink(args.out, composer, fps=source.config.fps)
            sinks.append(video)
        pipe = loop.pipeline(source, sinks)
        for _ in loop_args.progress(pipe.run(), len(source), "demo", args.quiet or args.json):
            pass
    finally:
        loop.close()
    report = pipe.report()
    total = time.perf_counter() - start
    written = count_video_frames(args.out) if video is not None else 0
    if video is not None and written != video.frames:
        raise RecordingError(
            f"{args.out} reads back with {written} frames, {video.frames} were written"
        )
    accuracy = scorer.summary()
    out = loop_args.report_json(report)
    out.update(
        video=str(args.out) if video else None,
        video_frames=written,
        total_time_s=total,
        detection_rate=scorer.detected / max(scorer.frames, 1),
        accuracy={k: {"median": v.median, "p95": v.p95} for k, v in accuracy.items()},
    )
    if picks is not None:
        out.update(picks.summary().as_dict(), object=args.object, seed=args.seed)

    def text() -> None:
        units = {
            "tip_error_seen": ("fingertips seen (3D)", "mm", 1e3),
            "tip_error_all": ("fingertips all (3D)", "mm", 1e3),
            "palm_position": ("palm position", "mm", 1e3),
            "palm_rotation": ("palm orientation", "deg", 180 / math.pi),
            "joint_angles": ("joint angles (mean |err|)", "deg", 180 / math.pi),
            "keypoints": ("skeleton keypoints", "mm", 1e3),
            "robot_tips": ("robot fingertips vs target", "mm", 1e3),
        }
        print(
            f"handbridge demo: {args.sequence}, {report.frames} frames, robot {args.robot}, "
            f"method {args.method}"
        )
        print(f"hand detected in {scorer.detected}/{scorer.frames} frames")
        print(f"{'accuracy vs ground truth':<28} {'median':>8} {'p95':>8}  unit")
        for key, (label, unit, k) in units.items():
            if key in accuracy:
                a = accuracy[key]
                print(f"{label:<28} {a.median * k:>8.2f} {a.p95 * k:>8.2f}  {unit}")
        if picks is not None:
            p = picks.summary()
            print(
                f"pick {args.object}: lifted {'yes' if p.lifted else 'no'}, "
                f"{p.object_lift_m * 100:.1f} cm for >= 1 s, epsilon median "
                f"{p.grasp_epsilon_median:.3f}; wrist following {p.wrist_error_mm:.1f} mm / "
                f"{p.wrist_error_deg:.2f} deg (median, out of contact); vs the true wrist "
                f"{p.wrist_truth_error_mm:.1f} mm / {p.wrist_truth_error_deg:.2f} deg"
            )
        print()
        loop_args.print_speed(report)
        if video is not None:
            print(
                f"wrote {args.out} ({written} frames, "
                f"{video.composer.size[0]}x{video.composer.size[1]} px)"
            )
        print(f"total {total:.1f} s")

    print_result(args, out, text)
    return 0
