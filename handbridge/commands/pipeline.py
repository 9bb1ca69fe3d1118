"""The whole loop from the command line: demo, teleop, record, replay, export, serve, sim.

Handlers build stages with `handbridge.pipeline.build_loop`, run a `Pipeline`, and own
the terminal (progress bars, tables, ``--json``). Heavy imports happen inside handlers.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from handbridge.commands.hand import add_hand_size_options, hand_size
from handbridge.commands.vision import detector_argument
from handbridge.errors import (
    BridgeError,
    ConfigError,
    HandbridgeError,
    RecordingError,
    SourceError,
)
from handbridge.outputs import check_output, json_text

DEMO_FRAMES = 90
"""Frames of the default demo (6 s at 15 fps)."""
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")
"""Video file suffixes the OpenCV writers produce."""


# --------------------------------------------------------------------------- options


def _loop_options(p: argparse.ArgumentParser, simulate: bool = True) -> None:
    p.add_argument("--robot", default="allegro", help="robot (see `handbridge robots`)")
    p.add_argument("--side", choices=("right", "left"), default="right", help="hand side")
    p.add_argument(
        "--method", choices=("dtw", "icp"), default="dtw", help="stereo contour matching"
    )
    p.add_argument(
        "--retarget",
        choices=("fingertip", "joint_map", "gripper"),
        default=None,
        help="retargeting method (default: the robot config's)",
    )
    p.add_argument("--scene", default="empty", help="simulation scene (see handbridge.sim)")
    add_hand_size_options(p)
    p.add_argument(
        "--max-velocity", type=float, default=3.0, help="safety: joint speed limit [rad/s]"
    )
    p.add_argument("--no-safety", action="store_true", help="turn the safety filter off")
    detector_argument(p)
    p.add_argument(
        "--base",
        choices=("auto", "fixed", "floating"),
        default="auto",
        help="robot base: floating follows the human wrist (auto: floating in object scenes)",
    )
    p.add_argument(
        "--clutch",
        action="append",
        default=[],
        metavar="START:END",
        help="scripted clutch [s of frame time]: the robot holds still, then re-centres "
        "(repeatable)",
    )
    p.add_argument(
        "--workspace-scale",
        type=float,
        default=None,
        help="robot metres per human metre of wrist motion (default: the robot's hand scale)",
    )
    if simulate:
        p.add_argument("--no-sim", action="store_true", help="do not simulate the robot")


def _source_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "inputs",
        nargs="*",
        help="two videos, one side-by-side video, image folder(s), a .mcap capture, or camera:L,R",
    )
    p.add_argument("--synthetic", metavar="SEQUENCE", help="render a synthetic sequence instead")
    p.add_argument("--camera", metavar="L,R", help="live cameras by device index, e.g. 0,1")
    p.add_argument(
        "--fake-camera",
        action="store_true",
        help="a stand-in camera pair playing a rendered sequence (tests, no hardware)",
    )
    p.add_argument("--rig", type=Path, default=None, help="stereo rig file (default: built-in)")
    p.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--fps", type=float, default=None, help="frame rate of videos/folders [Hz]")
    p.add_argument("--sync-ms", type=float, default=10.0, help="camera pairing threshold [ms]")


def _clutch_spans(texts: list[str]) -> tuple[tuple[float, float], ...]:
    spans = []
    for text in texts:
        try:
            a, b = (float(v) for v in text.split(":"))
        except ValueError:
            raise ConfigError(
                f"--clutch {text!r} must be START:END in seconds, e.g. 2.0:3.5"
            ) from None
        spans.append((a, b))
    return tuple(spans)


def _wrist_drive(args: argparse.Namespace) -> Any:
    from handbridge.io.safety import WristDrive
    from handbridge.retarget.workspace import WorkspaceMap

    scale = getattr(args, "workspace_scale", None)
    return WristDrive(
        workspace=None if scale is None else WorkspaceMap(scale=scale),
        clutch=_clutch_spans(getattr(args, "clutch", [])),
    )


def _loop_config(args: argparse.Namespace, simulate: bool | None = None, **kw: Any) -> Any:
    from handbridge.io.safety import SafetyConfig
    from handbridge.pipeline import LoopConfig

    sim = (not getattr(args, "no_sim", False)) if simulate is None else simulate
    size = hand_size(args, args.side)
    return LoopConfig(
        base=getattr(args, "base", "auto"),
        wrist=_wrist_drive(args),
        **kw,
        robot=args.robot,
        side=args.side,
        method=args.method,
        retarget=args.retarget,
        scene=args.scene,
        hand_length=size.hand_length,
        finger_scales=size.finger_scales,
        estimate_size=size.estimate,
        simulate=sim,
        safety=None if args.no_safety else SafetyConfig(max_velocity=args.max_velocity),
        detector=args.detector,
    )


def _local_models() -> None:
    from handbridge.pipeline import use_checkout_models

    use_checkout_models()


def _rig(args: argparse.Namespace) -> Any:
    from handbridge.stereo import StereoRig, default_rig

    if getattr(args, "rig", None) is None:
        return default_rig()
    return StereoRig.load(args.rig)


def _check_frames(frames: int | None) -> None:
    if frames is not None and frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {frames}")


def _synthetic(
    args: argparse.Namespace, rig: Any, sequence: str, frames: int, pick: Any = None
) -> Any:
    import numpy as np

    from handbridge.render.source import HAND_LENGTH_RANGE, SyntheticSource

    return SyntheticSource(
        pick=pick,
        rig=rig,
        sequence=sequence,
        frames=frames,
        side=args.side,
        hand_length=float(np.clip(hand_size(args, args.side).hand_length, *HAND_LENGTH_RANGE)),
        with_object=bool(getattr(args, "with_object", False)),
        seed=int(getattr(args, "seed", 0)),
        masks=False,
    )


def _open_input(args: argparse.Namespace, rig: Any) -> Any:
    """The frame source the command-line options ask for."""
    from handbridge.io.sources import CameraSource, PlaybackCameras, open_source

    chosen = [bool(args.inputs), bool(args.synthetic), bool(args.camera), args.fake_camera]
    if sum(chosen) != 1:
        raise SourceError(
            "give exactly one input: files/folders/a capture, --synthetic SEQUENCE, "
            "--camera L,R or --fake-camera"
        )
    frames = args.frames
    if args.synthetic:
        return _synthetic(args, rig, args.synthetic, frames or DEMO_FRAMES)
    if args.fake_camera:
        synthetic = _synthetic(args, rig, "waving", frames or 45)
        cameras = PlaybackCameras(
            synthetic, synthetic.config.fps, (rig.left.width, rig.left.height)
        )
        return CameraSource(
            0,
            1,
            sync_threshold=args.sync_ms / 1e3,
            timestamps="device",
            capture_factory=cameras.capture,
        )
    if args.camera:
        try:
            left, right = (int(d) for d in args.camera.split(","))
        except ValueError:
            raise SourceError(
                f"--camera {args.camera!r} must be L,R device indices, e.g. 0,1"
            ) from None
        return CameraSource(
            left,
            right,
            sync_threshold=args.sync_ms / 1e3,
            width=rig.left.width,
            height=rig.left.height,
        )
    return open_source(args.inputs, fps=args.fps)


def _check_source_size(source: Any, rig: Any) -> None:
    size = getattr(source, "size", None)
    if size is not None and tuple(size) != (rig.left.width, rig.left.height):
        raise SourceError(
            f"the images are {size[0]}x{size[1]} but the rig is calibrated for "
            f"{rig.left.width}x{rig.left.height}; give the matching --rig"
        )


def _progress(iterable: Any, total: int | None, desc: str, quiet: bool) -> Iterator[Any]:
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, unit="frame", file=sys.stderr, disable=quiet)


def _ms(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x * 1e3:.2f}"


def _print_speed(report: Any) -> None:
    labels = {
        "wait": "source (render/read)",
        "track": "tracker",
        "ik": "human IK",
        "retarget": "retarget",
        "safety": "safety",
        "sim": "simulation",
        "sinks": "sinks (video, capture)",
    }
    print(f"{'stage':<24} {'median ms':>10} {'p95 ms':>10}")
    for s in report.stages:
        print(f"{labels.get(s.stage, s.stage):<24} {_ms(s.median):>10} {_ms(s.p95):>10}")
    lat = report.latency
    print(f"{'latency frame->command':<24} {_ms(lat.median):>10} {_ms(lat.p95):>10}")
    print(f"{report.frames} frames in {report.wall_time:.1f} s ({report.fps:.1f} frames/s)")


def _report_json(report: Any) -> dict[str, Any]:
    import dataclasses

    return {
        "frames": report.frames,
        "hand_frames": report.hand_frames,
        "wall_time_s": report.wall_time,
        "stages": {s.stage: {"median_s": s.median, "p95_s": s.p95} for s in report.stages},
        "latency": {"median_s": report.latency.median, "p95_s": report.latency.p95},
        "end_reason": report.end_reason,
        "source": {k: v for k, v in dataclasses.asdict(report).get("source_stats", {}).items()},
    }


# --------------------------------------------------------------------------- register


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add demo, teleop, record, replay, export, serve and sim to the handbridge parser."""
    raw = argparse.RawDescriptionHelpFormatter

    p = sub.add_parser(
        "demo",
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
            "  handbridge demo --sequence pick_and_lift --object mug --robot shadow --json"
        ),
        formatter_class=raw,
    )
    p.add_argument(
        "--sequence", default="waving", help="synthetic sequence (waving, pinch_grasp, ...)"
    )
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        help=f"frames to render (default {DEMO_FRAMES}; pick_and_lift: the whole 9 s)",
    )
    p.add_argument(
        "--object",
        choices=("cube", "cylinder", "sphere", "mug"),
        default=None,
        help="the object of --sequence pick_and_lift (on the table of the robot's scene)",
    )
    p.add_argument("--with-object", action="store_true", help="the sequence's object variant")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic sequence")
    p.add_argument("--out", type=Path, default=Path("demo.mp4"), help="video to write")
    p.add_argument("--panel", default="480x360", help="size of each of the 4 video panels")
    p.add_argument("--no-video", action="store_true", help="do not write the video")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _loop_options(p, simulate=False)
    p.set_defaults(func=_demo)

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
    _source_options(t)
    t.add_argument("--record", type=Path, default=None, help="also capture to this .mcap")
    t.add_argument(
        "--images",
        choices=("zstd", "png", "jpeg", "none"),
        default="zstd",
        help="camera image encoding: zstd (lossless, fast), png (lossless), jpeg (lossy)",
    )
    t.add_argument("--video", type=Path, default=None, help="video when there is no viewer")
    t.add_argument("--viewer", choices=("auto", "on", "off"), default="auto")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    _loop_options(t, simulate=False)
    t.set_defaults(func=_teleop, base="floating")  # teleop moves the hand by default

    r = sub.add_parser(
        "record",
        help="capture a run to MCAP (images, observations, poses, commands, sim state)",
        description=(
            "Runs the loop on a source and records everything to an MCAP capture with "
            "JSON-schema channels, flushed in chunks so a killed capture keeps what was "
            "flushed. Lossless images (zstd, the default, or png) let `handbridge replay` "
            "reproduce the commands bit for bit."
        ),
        epilog="example: handbridge record --synthetic pinch_grasp --frames 60 --out pinch.mcap",
        formatter_class=raw,
    )
    _source_options(r)
    r.add_argument("--out", type=Path, required=True, help="capture file (.mcap)")
    r.add_argument(
        "--images",
        choices=("zstd", "png", "jpeg", "none"),
        default="zstd",
        help="camera image encoding: zstd (lossless, fast), png (lossless), jpeg (lossy)",
    )
    r.add_argument("--overwrite", action="store_true", help="replace an existing capture")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    _loop_options(r)
    r.set_defaults(func=_record)

    rp = sub.add_parser(
        "replay",
        help="replay a capture: re-run the loop on its images and compare the commands",
        description=(
            "Rebuilds the recorded loop (robot, method, safety, rig) and runs it on the "
            "capture's images; every robot command must equal the recorded one bit for bit "
            "(lossless zstd/png captures). Captures without images replay their commands into "
            "the simulation and compare the simulated states."
        ),
        epilog="example: handbridge replay pinch.mcap --video replay.mp4",
        formatter_class=raw,
    )
    rp.add_argument("capture", type=Path, help="capture file (.mcap)")
    rp.add_argument("--video", type=Path, default=None, help="also write a video")
    rp.add_argument("--commands-only", action="store_true", help="skip re-tracking")
    rp.add_argument("--json", action="store_true", help="print the result as JSON")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    rp.set_defaults(func=_replay)

    e = sub.add_parser(
        "export",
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
        formatter_class=raw,
    )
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
    e.add_argument("--json", action="store_true", help="print the summary as JSON")
    e.set_defaults(func=_export)

    s = sub.add_parser(
        "serve",
        help="track and publish poses and robot commands over ZeroMQ",
        description=(
            "Runs tracking and retargeting on a source and publishes poses and commands "
            "(versioned JSON messages) on a ZeroMQ PUB socket. Binds to loopback unless "
            "told otherwise; any other address needs CURVE keys (--make-keys) or it refuses."
        ),
        epilog="example: handbridge serve --synthetic waving --bind tcp://127.0.0.1:5556",
        formatter_class=raw,
    )
    _source_options(s)
    s.add_argument("--bind", default=None, help="endpoint (default tcp://127.0.0.1:5556)")
    s.add_argument("--port", type=int, default=None, help="port on 127.0.0.1 (shortcut)")
    s.add_argument("--keys", type=Path, default=None, help="CURVE server key folder")
    s.add_argument("--make-keys", type=Path, default=None, help="create a key set and exit")
    s.add_argument("--wait", type=float, default=0.5, help="seconds to let subscribers join")
    s.add_argument("--realtime", action="store_true", help="pace frames at the source's rate")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _loop_options(s, simulate=False)
    s.set_defaults(func=_serve)

    m = sub.add_parser(
        "sim",
        help="simulate a robot hand driven by commands from `handbridge serve`",
        description=(
            "Subscribes to a `handbridge serve` and drives the MuJoCo simulation with every "
            "valid command; malformed messages are dropped and counted. Prints latency and "
            "drop statistics."
        ),
        epilog="example: handbridge sim --connect tcp://127.0.0.1:5556 --robot allegro",
        formatter_class=raw,
    )
    m.add_argument("--connect", required=True, help="publisher endpoint, tcp://HOST:PORT")
    m.add_argument("--robot", default="allegro", help="robot (must match the server's)")
    m.add_argument("--side", choices=("right", "left"), default="right")
    m.add_argument("--scene", default="empty", help="simulation scene")
    m.add_argument("--keys", type=Path, default=None, help="CURVE client key folder")
    m.add_argument("--frames", type=int, default=None, help="stop after this many commands")
    m.add_argument("--idle", type=float, default=5.0, help="stop after this long without data")
    m.add_argument("--video", type=Path, default=None, help="render the robot to a video")
    m.add_argument("--json", action="store_true", help="print the summary as JSON")
    m.set_defaults(func=_sim)


# --------------------------------------------------------------------------- demo


def _panel(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--panel {text!r} must be WIDTHxHEIGHT, e.g. 480x360") from None
    return w, h


def _pick_setup(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The pick script and the loop settings of ``--sequence pick_and_lift``: the human's
    table is the robot's mapped back by the workspace map, the robot's object starts where
    the human's maps to, and simulated time runs at the sequence's frame rate."""
    import numpy as np

    from handbridge.render.pick import PickScript
    from handbridge.retarget.config import config_for
    from handbridge.retarget.workspace import WorkspaceMap
    from handbridge.sim.scenes import OBJECT_SPAWN_SITE, load_scene

    if args.sequence != "pick_and_lift":
        if args.object is not None:
            raise ConfigError(f"--object goes with --sequence pick_and_lift, not {args.sequence!r}")
        return None, {}
    if args.object is None:
        raise ConfigError(
            "--sequence pick_and_lift needs --object: 'cube', 'cylinder', 'mug', 'sphere'"
        )
    ws = _wrist_drive(args).workspace or WorkspaceMap()
    if ws.scale is None:
        ws = ws.with_scale(config_for(args.robot, args.side).scaling.scale)
    spec = load_scene(args.object)
    table = np.eye(4)
    table[:3, 3] = spec.site(OBJECT_SPAWN_SITE).pos
    scale = float(config_for(args.robot, args.side).scaling.scale if ws.scale is None else ws.scale)
    script = PickScript(args.object, scale, tuple(map(tuple, ws.pose_to_left(table))))
    return script, {"scene": args.object, "workspace": ws}


def _place_robot(loop: Any, source: Any) -> None:
    """Start the floating robot hand where the human's first wrist pose maps (the
    scenario's start, like the object's place; from then on only the tracked wrist moves
    it)."""
    if loop.wrist is None:
        return
    first = source.motion.sample([0.0]).wrist_poses[0]
    root = loop.wrist.mapper.target(source.world_to_left @ first)
    loop.simulation.reset(base=root)
    loop.wrist.safety.reset(root)


def _object_start(source: Any, workspace: Any) -> tuple[float, ...]:
    """(7,) the robot object's start pose: the human's mapped by the workspace map."""
    from handbridge.io.safety import pose7

    first = source.motion.sample([0.0]).object_poses[0]
    return tuple(pose7(workspace.pose(source.world_to_left @ first)).tolist())


def _demo(args: argparse.Namespace) -> int:
    import dataclasses

    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    _local_models()
    from handbridge.io.video import DemoComposer, VideoSink, count_video_frames
    from handbridge.pipeline import TruthScorer, build_loop
    from handbridge.render.pick import PICK_PERIOD

    pick, extra = _pick_setup(args)
    fps = 15.0
    if args.frames is None:
        args.frames = DEMO_FRAMES if pick is None else math.ceil(PICK_PERIOD * fps)
    _check_frames(args.frames)
    if not args.no_video:
        check_output(args.out, "--out", suffixes=VIDEO_SUFFIXES)
    start = time.perf_counter()
    panel = _panel(args.panel)
    config = _loop_config(args, simulate=True)
    if pick is not None:
        args.scene = extra["scene"]
        config = _loop_config(args, simulate=True)
    source = _synthetic(args, None, args.sequence, args.frames, pick)
    if pick is not None:
        wrist = dataclasses.replace(config.wrist, workspace=extra["workspace"])
        config = dataclasses.replace(
            config,
            wrist=wrist,
            object_pose=_object_start(source, extra["workspace"]),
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
            _place_robot(loop, source)
        scorer = TruthScorer(loop.ik)
        sinks: list[Any] = [scorer]
        if pick is not None and loop.wrist is not None:
            from handbridge.sim.pick import PickScorer

            picks = PickScorer(loop.simulation, loop.wrist.mapper)
            sinks.append(picks)
        video = None
        if not args.no_video:
            composer = DemoComposer(loop.rig, loop.ik, panel, _robot_render(loop))
            video = VideoSink(args.out, composer, fps=source.config.fps)
            sinks.append(video)
        pipe = loop.pipeline(source, sinks)
        for _ in _progress(pipe.run(), len(source), "demo", args.quiet or args.json):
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
    if args.json:
        out = _report_json(report)
        out.update(
            video=str(args.out) if video else None,
            video_frames=written,
            total_time_s=total,
            detection_rate=scorer.detected / max(scorer.frames, 1),
            accuracy={k: {"median": v.median, "p95": v.p95} for k, v in accuracy.items()},
        )
        if picks is not None:
            out.update(picks.summary().as_dict(), object=args.object, seed=args.seed)
        print(json_text(out, indent=2))
        return 0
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
    _print_speed(report)
    if video is not None:
        print(
            f"wrote {args.out} ({written} frames, "
            f"{video.composer.size[0]}x{video.composer.size[1]} px)"
        )
    print(f"total {total:.1f} s")
    return 0


# --------------------------------------------------------------------------- teleop/record


def _robot_render(loop: Any) -> Any:
    """The simulation's renderer in a thread of its own (see `RenderThread`), or None."""
    from handbridge.io.video import RenderThread

    if loop.simulation is None:
        return None
    return RenderThread(loop.simulation.render, loop.simulation.close)


def _run_loop(args: argparse.Namespace, loop: Any, source: Any, sinks: list[Any], desc: str) -> Any:
    pipe = loop.pipeline(source, sinks)
    total = args.frames or (len(source) if hasattr(source, "__len__") else None)
    try:
        for _ in _progress(
            pipe.run(args.frames), total, desc, args.quiet or getattr(args, "json", False)
        ):
            pass
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        loop.close()
    return pipe.report()


def _capture(args: argparse.Namespace) -> Any:
    from handbridge.io.recorder import CaptureConfig

    fmt: Any = "zstd" if args.images == "none" else args.images  # argparse checked it
    return CaptureConfig(image_format=fmt, images=args.images != "none")


def _teleop(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    _local_models()
    from handbridge.io.recorder import CaptureWriter
    from handbridge.io.video import DemoComposer, VideoSink
    from handbridge.io.viewer import ViewerSink, has_display
    from handbridge.pipeline import CaptureSink, build_loop

    _check_frames(args.frames)
    if args.video is not None:
        check_output(args.video, "--video", suffixes=VIDEO_SUFFIXES)
    if args.record is not None:
        check_output(args.record, "--record", suffixes=(".mcap",), overwrite=False)
    rig = _rig(args)
    source = _open_input(args, rig)
    try:
        _check_source_size(source, rig)
        loop = build_loop(_loop_config(args, simulate=True), rig)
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
            composer = DemoComposer(loop.rig, loop.ik, (480, 360), _robot_render(loop))
            sinks.append(VideoSink(video, composer, fps=30.0))
        if args.record is not None:
            sinks.append(CaptureSink(CaptureWriter(args.record, loop.metadata(), _capture(args))))
    except BaseException:
        for sink in sinks:
            sink.close()
        source.close()
        loop.close()
        raise
    report = _run_loop(args, loop, source, sinks, "teleop")
    _print_speed(report)
    if not viewer:
        print(f"wrote {args.video or 'teleop.mp4'}")
    if args.record is not None:
        print(f"captured {args.record}")
    if report.end_reason:
        print(f"source ended: {report.end_reason}")
    return 0


def _record(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    _local_models()
    from handbridge.io.recorder import CaptureReader, CaptureWriter
    from handbridge.pipeline import CaptureSink, build_loop

    _check_frames(args.frames)
    if args.out.exists() and not args.overwrite:
        raise RecordingError(f"capture {str(args.out)!r} already exists; use --overwrite")
    check_output(args.out, "--out", suffixes=(".mcap",))
    rig = _rig(args)
    source = _open_input(args, rig)
    try:
        _check_source_size(source, rig)
        loop = build_loop(_loop_config(args), rig)
    except BaseException:
        source.close()
        raise
    config = _capture(args)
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
    report = _run_loop(args, loop, source, [CaptureSink(writer)], "record")
    summary = CaptureReader(args.out).summary
    print(f"captured {args.out}: {report.frames} frames, {summary.image_pairs} image pairs")
    for topic, n in sorted(summary.counts.items()):
        print(f"  {topic:<22} {n:>6}")
    if report.end_reason:
        print(f"source ended: {report.end_reason}")
    return 0


# --------------------------------------------------------------------------- replay


def _capture_loop(reader: Any, simulate: bool) -> Any:
    import dataclasses

    from handbridge.pipeline import LoopConfig, build_loop
    from handbridge.stereo import StereoRig

    meta = reader.metadata
    try:
        loop_record = json.loads(meta["loop"])
        rig = StereoRig.from_record(json.loads(meta["rig"]))
        config = dataclasses.replace(LoopConfig.from_record(loop_record), simulate=simulate)
    except (KeyError, ValueError, TypeError, AttributeError, HandbridgeError) as exc:
        raise RecordingError(
            f"capture {str(reader.path)!r} does not say how it was made (loop/rig metadata: "
            f"{exc}); record it with `handbridge record`"
        ) from None
    return build_loop(config, rig)


def _replay(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    _local_models()
    import numpy as np

    from handbridge.io.recorder import TOPIC_COMMAND, TOPIC_STATE, CaptureReader
    from handbridge.io.sources import RecordingSource
    from handbridge.io.video import DemoComposer, VideoSink

    if args.video is not None:
        check_output(args.video, "--video", suffixes=VIDEO_SUFFIXES)
    reader = CaptureReader(args.capture)
    summary = reader.summary
    recorded = iter(reader.decoded(TOPIC_COMMAND))
    lossless = summary.image_pairs > 0 and not args.commands_only
    fmt = None
    if lossless:
        first = next(iter(reader.messages(["/camera/left/image"])), None)
        fmt = None if first is None else first.record["format"]
    has_states = summary.counts.get(TOPIC_STATE, 0) > 0
    loop = _capture_loop(reader, simulate=bool(args.video) or (not lossless and has_states))
    compared = matched = 0
    max_dq = 0.0
    first_bad: int | None = None
    try:
        if lossless:
            sinks: list[Any] = []
            if args.video:
                render = loop.simulation.render if loop.simulation is not None else None
                sinks.append(
                    VideoSink(args.video, DemoComposer(loop.rig, loop.ik, (480, 360), render))
                )
            pipe = loop.pipeline(RecordingSource(args.capture), sinks)
            for result in _progress(
                pipe.run(), summary.image_pairs, "replay", args.quiet or args.json
            ):
                if result.command is None:
                    continue
                item = next(recorded, None)
                if item is None:
                    break
                _, want = item
                compared += 1
                if want.replays(result.command):
                    matched += 1
                else:
                    first_bad = want.index if first_bad is None else first_bad
                    if want.q.shape == result.command.q.shape:
                        max_dq = max(max_dq, float(np.max(np.abs(want.q - result.command.q))))
            what = "commands re-computed from the recorded images"
        else:
            simulation = loop.simulation
            if simulation is None:
                raise RecordingError(
                    f"capture {str(args.capture)!r} has neither images nor simulator states; "
                    "nothing to replay"
                )
            states = iter(reader.decoded(TOPIC_STATE))
            for _, command in recorded:
                if command.base_pose.size and simulation.floating:
                    from handbridge.sim.base import matrix_from_pose7

                    simulation.set_base_target(matrix_from_pose7(command.base_pose))
                state = simulation.step(command.as_dict())
                item = next(states, None)
                if item is None:
                    break
                compared += 1
                want_state = item[1]
                if want_state.qpos.tobytes() == state.qpos.tobytes():
                    matched += 1
                else:
                    first_bad = command.index if first_bad is None else first_bad
                    max_dq = max(max_dq, float(np.max(np.abs(want_state.qpos - state.qpos))))
            what = "simulated states from the recorded commands"
    finally:
        loop.close()
    exact = compared > 0 and matched == compared
    result = {
        "capture": str(args.capture),
        "compared": compared,
        "matched": matched,
        "exact": exact,
        "what": what,
        "image_format": fmt,
        "max_abs_difference": max_dq,
        "first_mismatch_index": first_bad,
        "truncated": summary.truncated,
    }
    if args.json:
        print(json_text(result, indent=2))
    else:
        print(f"replay {args.capture}: {what}")
        print(
            f"  {matched}/{compared} reproduced bit-exactly"
            + ("" if exact else f"; max |diff| {max_dq:.3g}")
        )
        if fmt == "jpeg":
            print("  note: JPEG captures are lossy; record with --images zstd to replay exactly")
        if summary.truncated:
            print(f"  note: {summary.truncated}")
    return 0 if exact else 1


# --------------------------------------------------------------------------- export


def _export(args: argparse.Namespace) -> int:
    from handbridge.io.export import export_hdf5

    _local_models()
    if args.format == "lerobot":
        return _export_lerobot(args)
    for flag in ("append", "task", "fps", "no_videos"):
        if getattr(args, flag) not in (None, False):
            raise ConfigError(
                f"--{flag.replace('_', '-')} applies to --format lerobot, not robomimic"
            )
    check_output(args.out, "--out", suffixes=(".hdf5", ".h5"), overwrite=args.overwrite)
    summary = export_hdf5(args.captures, args.out, overwrite=args.overwrite)
    if args.json:
        print(
            json_text(
                {
                    "path": str(summary.path),
                    "demos": summary.demos,
                    "samples": summary.samples,
                    "robot": summary.robot,
                    "truncated": list(summary.truncated),
                }
            )
        )
    else:
        print(
            f"wrote {summary.path}: {summary.demos} demos, {summary.samples} samples, "
            f"robot {summary.robot}"
        )
        for path in summary.truncated:
            print(f"  note: {path} was cut short; exported up to its last complete chunk")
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
    if args.json:
        print(json_text(result))
        return 0
    verb = "appended to" if summary.appended else "wrote"
    print(
        f"{verb} {summary.path} (LeRobot v3.0): {summary.episodes} episodes, "
        f"{summary.frames} frames; now {summary.total_episodes} episodes, "
        f"{summary.total_frames} frames at {summary.fps} fps, robot {summary.robot}"
    )
    print(f"  features: {', '.join(summary.features)}")
    for path in summary.truncated:
        print(f"  note: {path} was cut short; exported up to its last complete chunk")
    return 0


# --------------------------------------------------------------------------- bridge


def _serve(args: argparse.Namespace) -> int:
    from handbridge.io.bridge import DEFAULT_ENDPOINT, Publisher, make_keys

    if args.make_keys is not None:
        server, client = make_keys(args.make_keys)
        print(f"server keys: {server}  (serve --keys {server})")
        print(f"client keys: {client}  (sim --keys {client}; copy to the subscriber)")
        return 0
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    _local_models()
    from handbridge.pipeline import PublisherSink, build_loop

    _check_frames(args.frames)
    if args.bind and args.port is not None:
        raise ConfigError("give --bind or --port, not both")
    endpoint = args.bind or (
        f"tcp://127.0.0.1:{args.port}" if args.port is not None else DEFAULT_ENDPOINT
    )
    publisher = Publisher(endpoint, keys=args.keys)
    try:
        rig = _rig(args)
        source = _open_input(args, rig)
        _check_source_size(source, rig)
        loop = build_loop(_loop_config(args, simulate=False), rig)
    except BaseException:
        publisher.close()
        raise
    print(f"publishing on {publisher.url}" + (" (CURVE)" if publisher.curve else ""), flush=True)
    time.sleep(max(0.0, args.wait))
    paced: Any = (
        _paced(source, args.fps or getattr(getattr(source, "config", None), "fps", 15.0))
        if args.realtime
        else source
    )
    report = _run_loop(args, loop, paced, [PublisherSink(publisher)], "serve")
    if hasattr(source, "close"):
        source.close()
    failures = publisher.auth_failures
    publisher.close()
    if args.json:
        out = _report_json(report)
        out["sent"] = publisher.sent
        out["auth_failures"] = failures
        print(json_text(out))
    else:
        _print_speed(report)
        print(f"published {publisher.sent} messages")
    if failures:
        print(_auth_failed("this publisher's subscribers", failures), file=sys.stderr)
    return 0


def _auth_failed(peer: str, failures: dict[str, int]) -> str:
    from handbridge.io.bridge import HANDSHAKE_FAILURES

    why = "; ".join(f"{n}x {HANDSHAKE_FAILURES.get(k, k)}" for k, n in sorted(failures.items()))
    return f"authentication with {peer} failed: {why}"


def _paced(source: Any, fps: float) -> Iterator[Any]:
    """Frames no faster than ``fps`` (a live source's pace)."""
    period = 1.0 / fps
    next_time = time.perf_counter()
    for frame in source:
        delay = next_time - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        next_time += period
        yield frame


def _sim(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    _local_models()
    import numpy as np

    from handbridge.io.bridge import Subscriber
    from handbridge.retarget.config import config_for
    from handbridge.sim import HandSimulation

    _check_frames(args.frames)
    if not (math.isfinite(args.idle) and 0 < args.idle <= 86400):
        raise ConfigError(f"--idle must be a number of seconds in (0, 86400], got {args.idle}")
    if args.video is not None:
        check_output(args.video, "--video", suffixes=VIDEO_SUFFIXES)
    config = config_for(args.robot, args.side)
    robot = config.build_robot()
    simulation = HandSimulation(robot, args.scene)
    writer = None
    subscriber = Subscriber(args.connect, kinds=("command", "heartbeat"), keys=args.keys)
    applied = rejected = 0
    steps: list[float] = []
    try:
        if args.video is not None:
            import cv2

            writer = cv2.VideoWriter(
                str(args.video), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (480, 360)
            )
            if not writer.isOpened():
                raise RecordingError(f"cannot write a video to {str(args.video)!r}")
        print(f"subscribed to {args.connect}; robot {config.name}", file=sys.stderr, flush=True)
        last = time.monotonic()
        while args.frames is None or applied < args.frames:
            message = subscriber.receive(timeout=0.2)
            failures = subscriber.auth_failures
            if failures and subscriber.accepted == 0:
                raise BridgeError(_auth_failed(args.connect, failures))
            if message is None:
                if time.monotonic() - last > args.idle:
                    break
                continue
            last = time.monotonic()
            if message.kind != "command":
                continue
            t0 = time.perf_counter()
            try:
                simulation.step(message.value)
            except HandbridgeError as exc:  # valid, but not for this robot: count, go on
                rejected += 1
                if rejected == 1:
                    print(f"rejected a command: {exc}", file=sys.stderr)
                continue
            steps.append(time.perf_counter() - t0)
            if len(steps) > 10_000:
                del steps[:5_000]
            applied += 1
            if writer is not None:
                writer.write(np.ascontiguousarray(simulation.render(480, 360)[:, :, ::-1]))
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        stats = subscriber.stats
        subscriber.close()
        if writer is not None:
            writer.release()
        simulation.close()
    out = {
        "received": stats.received,
        "accepted": stats.accepted,
        "applied": applied,
        "rejected": rejected,
        "dropped": stats.dropped,
        "reconnects": stats.reconnects,
        "auth_failures": stats.auth_failures,
        "latency_p50_ms": stats.latency_p50 * 1e3,
        "latency_p95_ms": stats.latency_p95 * 1e3,
        "sim_step_median_ms": float(np.median(steps)) * 1e3 if steps else math.nan,
    }
    if args.json:
        print(json_text(out))
    else:
        print(f"applied {applied} commands ({stats.accepted} valid messages of {stats.received})")
        if rejected:
            print(f"rejected {rejected} commands the simulation cannot run (another robot?)")
        dropped = ", ".join(f"{k} {v}" for k, v in sorted(stats.dropped.items())) or "none"
        print(f"dropped: {dropped}")
        if stats.reconnects:
            print(f"reconnected {stats.reconnects} times (the publisher's link was dropped)")
        print(
            f"latency publish->receive: median {_ms(stats.latency_p50)} ms, "
            f"p95 {_ms(stats.latency_p95)} ms"
        )
    return 0
