"""What every command that runs the loop shares: its options, source and progress.

`loop_options` and `source_options` add the options; `loop_config`, `open_input` and
`rig_from` turn them into the library's values; `run_loop`, `progress` and
`print_speed` own the terminal while a `Pipeline` runs.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from handbridge.commands.hand import add_hand_size_options, hand_size
from handbridge.commands.options import robot_option, side_option
from handbridge.commands.vision import detector_argument
from handbridge.errors import ConfigError, SourceError

DEMO_FRAMES = 90
"""Frames of the default demo (6 s at 15 fps)."""
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")
"""Video file suffixes the OpenCV writers produce."""


def loop_options(p: argparse.ArgumentParser, simulate: bool = True) -> None:
    """Options of every command that runs the loop (robot, methods, safety, base)."""
    robot_option(p, "robot (see `handbridge robots`)")
    side_option(p, help="hand side")
    p.add_argument(
        "--hands",
        type=int,
        default=1,
        help="1 (default) or 2: both hands tracked, each driving its own robot hand "
        "(--robot the right, --robot-left the left; hand 0 is the user's left hand)",
    )
    p.add_argument(
        "--robot-left",
        default=None,
        help="with --hands 2: the left hand's robot (default: the left model of --robot)",
    )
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
    p.add_argument(
        "--no-grasp",
        action="store_true",
        help="send the retargeted finger targets as they are: no grasp controller closing "
        "and squeezing the robot's fingers on the object (handbridge.sim.grasp)",
    )
    if simulate:
        p.add_argument("--no-sim", action="store_true", help="do not simulate the robot")


def source_options(p: argparse.ArgumentParser) -> None:
    """Options that pick the frame source (`open_input`)."""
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


def two_hands(args: argparse.Namespace) -> bool:
    """Whether the options ask for the two-hand loop (``--hands 2``).

    Raises:
        ConfigError: ``--hands`` other than 1 or 2, or ``--robot-left`` with one hand.
    """
    from handbridge.retarget.pair import check_hands

    hands = check_hands(getattr(args, "hands", 1))
    if hands == 1 and getattr(args, "robot_left", None) is not None:
        raise ConfigError("--robot-left needs --hands 2 (one hand: --robot and --side)")
    return hands == 2


def clutch_spans(texts: list[str]) -> tuple[tuple[float, float], ...]:
    """``--clutch START:END`` texts as (start, end) spans [s]."""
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


def wrist_drive(args: argparse.Namespace) -> Any:
    """The wrist drive of ``--workspace-scale`` and ``--clutch``."""
    from handbridge.retarget.teleop_safety import WristDrive
    from handbridge.retarget.workspace import WorkspaceMap

    scale = getattr(args, "workspace_scale", None)
    return WristDrive(
        workspace=None if scale is None else WorkspaceMap(scale=scale),
        clutch=clutch_spans(getattr(args, "clutch", [])),
    )


def loop_config(args: argparse.Namespace, simulate: bool | None = None, **kw: Any) -> Any:
    """The `LoopConfig` of the loop options (``kw``: further fields)."""
    from handbridge.pipeline import LoopConfig
    from handbridge.retarget.teleop_safety import SafetyConfig

    sim = (not getattr(args, "no_sim", False)) if simulate is None else simulate
    size = hand_size(args, args.side)
    return LoopConfig(
        base=getattr(args, "base", "auto"),
        wrist=wrist_drive(args),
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
        grasp=not getattr(args, "no_grasp", False),
    )


def local_models() -> None:
    """Find the robot models of a checkout (`use_checkout_models`)."""
    from handbridge.pipeline import use_checkout_models

    use_checkout_models()


def prepare_loop() -> None:
    """What a command that runs the loop does first: pick the GL backend (before anything
    imports mujoco), then find the checkout's robot models (`local_models`)."""
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    local_models()


def rig_from(args: argparse.Namespace) -> Any:
    """The stereo rig of ``--rig`` (default: the built-in rig)."""
    from handbridge.stereo import StereoRig, default_rig

    if getattr(args, "rig", None) is None:
        return default_rig()
    return StereoRig.load(args.rig)


def check_frames(frames: int | None) -> None:
    """Refuse a ``--frames`` below 1."""
    if frames is not None and frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {frames}")


def synthetic(
    args: argparse.Namespace, rig: Any, sequence: str, frames: int, pick: Any = None
) -> Any:
    """A synthetic source of ``sequence`` with the hand size and seed options."""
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


def open_input(args: argparse.Namespace, rig: Any) -> Any:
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
        return synthetic(args, rig, args.synthetic, frames or DEMO_FRAMES)
    if args.fake_camera:
        played = synthetic(args, rig, "waving", frames or 45)
        cameras = PlaybackCameras(played, played.config.fps, (rig.left.width, rig.left.height))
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


def check_source_size(source: Any, rig: Any) -> None:
    """Refuse images whose size is not the rig's."""
    size = getattr(source, "size", None)
    if size is not None and tuple(size) != (rig.left.width, rig.left.height):
        raise SourceError(
            f"the images are {size[0]}x{size[1]} but the rig is calibrated for "
            f"{rig.left.width}x{rig.left.height}; give the matching --rig"
        )


def progress(iterable: Any, total: int | None, desc: str, quiet: bool) -> Iterator[Any]:
    """``iterable`` with a progress bar on stderr (none when ``quiet``)."""
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, unit="frame", file=sys.stderr, disable=quiet)


def ms(x: float) -> str:
    """Seconds as milliseconds text, "-" when not finite."""
    return "-" if not math.isfinite(x) else f"{x * 1e3:.2f}"


def print_speed(report: Any) -> None:
    """The per-stage speed table of a `PipelineReport`."""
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
        print(f"{labels.get(s.stage, s.stage):<24} {ms(s.median):>10} {ms(s.p95):>10}")
    lat = report.latency
    print(f"{'latency frame->command':<24} {ms(lat.median):>10} {ms(lat.p95):>10}")
    print(f"{report.frames} frames in {report.wall_time:.1f} s ({report.fps:.1f} frames/s)")


def report_json(report: Any) -> dict[str, Any]:
    """A `PipelineReport` as JSON-ready values."""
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


def robot_render(loop: Any) -> Any:
    """The simulation's renderer in a thread of its own (see `RenderThread`), or None."""
    from handbridge.io.video import RenderThread

    if loop.simulation is None:
        return None
    return RenderThread(loop.simulation.render, loop.simulation.close)


def run_loop(args: argparse.Namespace, loop: Any, source: Any, sinks: list[Any], desc: str) -> Any:
    """Run ``loop`` on ``source`` with ``sinks`` under a progress bar; its report."""
    pipe = loop.pipeline(source, sinks)
    total = args.frames or (len(source) if hasattr(source, "__len__") else None)
    try:
        for _ in progress(
            pipe.run(args.frames), total, desc, args.quiet or getattr(args, "json", False)
        ):
            pass
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        loop.close()
    return pipe.report()
