"""``--hands 2`` of ``demo``, ``record``, ``replay`` and ``export``: the two-hand loop.

Each function takes the parsed options of its command (the one-hand command's, plus
``--hands`` and ``--robot-left``) and runs `handbridge.pipeline_bimanual` instead of the
one-hand loop: rendered two-hand sequences (``--synthetic``, one of the bimanual
sequences) -> two-hand tracker -> IK per hand -> a pair of robot hands -> the pair
simulation; captures with per-hand topics (`handbridge.io.capture_pair`).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from handbridge.commands.output import print_result
from handbridge.errors import ConfigError

DEFAULT_SEQUENCE = "wave_and_pinch"
"""The sequence of ``--hands 2`` when none is given."""

ONE_HAND_DEFAULT = "waving"
"""``demo --sequence``'s default (one hand), replaced by `DEFAULT_SEQUENCE` with two."""


def _loop(args: argparse.Namespace, simulate: bool = True) -> Any:
    from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
    from handbridge.retarget.teleop_safety import SafetyConfig

    if getattr(args, "side", "right") not in (None, "right"):
        raise ConfigError(
            "--side does not apply with --hands 2 (hand 0 is the left hand, hand 1 the right); "
            "name the robots with --robot (right) and --robot-left"
        )
    if getattr(args, "no_safety", False):
        raise ConfigError("--no-safety is refused with --hands 2: the pair guard always runs")
    config = BimanualLoopConfig(
        robot=args.robot,
        robot_left=getattr(args, "robot_left", None),
        method=getattr(args, "method", "dtw") or "dtw",
        retarget=getattr(args, "retarget", None),
        scene=_scene(args),
        hand_length=getattr(args, "hand_length", 0.18) or 0.18,
        simulate=simulate and not getattr(args, "no_sim", False),
        safety=SafetyConfig(),
    )
    return BimanualLoop(config)


def _scene(args: argparse.Namespace) -> str:
    scene = getattr(args, "scene", None) or "table"
    return "table" if scene == "empty" else scene  # two floating hands want the table


def _source(args: argparse.Namespace, loop: Any) -> Any:
    """A rendered bimanual sequence (``--synthetic``, the default), live cameras
    (``--camera L,R``) or recorded inputs (files, folders, a capture)."""
    from handbridge.render.bimanual import BimanualSource

    inputs = getattr(args, "inputs", None)
    camera = getattr(args, "camera", None)
    fake = bool(getattr(args, "fake_camera", False))
    if sum(map(bool, (inputs, camera, getattr(args, "synthetic", None), fake))) > 1:
        raise ConfigError(
            "give one input: files/folders/a capture, --synthetic, --camera or --fake-camera"
        )
    if fake:
        return _fake_cameras(args, loop)
    if camera:
        from handbridge.io.sources import CameraSource

        try:
            left, right = (int(d) for d in camera.split(","))
        except ValueError:
            raise ConfigError(f"--camera {camera!r} must be L,R device indices, e.g. 0,1") from None
        sync = getattr(args, "sync_ms", 10.0) / 1e3
        size = (loop.rig.left.width, loop.rig.left.height)
        return CameraSource(left, right, sync_threshold=sync, width=size[0], height=size[1])
    if inputs:
        from handbridge.io.sources import open_source

        return open_source(inputs, fps=getattr(args, "fps", None))
    sequence = getattr(args, "synthetic", None)
    if sequence is None:  # demo's --sequence; its one-hand default becomes the two-hand one
        demo = getattr(args, "sequence", None)
        sequence = DEFAULT_SEQUENCE if demo in (None, ONE_HAND_DEFAULT) else demo
    frames = getattr(args, "frames", None) or 60
    return BimanualSource(
        sequence=sequence,
        frames=int(frames),
        seed=int(getattr(args, "seed", 0) or 0),
        rig=loop.rig,
    )


def _fake_cameras(args: argparse.Namespace, loop: Any) -> Any:
    """``--fake-camera`` with two hands: a rendered two-hand sequence (``--sequence`` or
    the default) played through two stand-in cameras, paired like live ones."""
    from handbridge.io.sources import CameraSource, PlaybackCameras
    from handbridge.render.bimanual import BimanualSource

    demo = getattr(args, "sequence", None)
    played = BimanualSource(
        sequence=DEFAULT_SEQUENCE if demo in (None, ONE_HAND_DEFAULT) else demo,
        frames=int(getattr(args, "frames", None) or 45),
        seed=int(getattr(args, "seed", 0) or 0),
        rig=loop.rig,
        masks=False,
    )
    size = (loop.rig.left.width, loop.rig.left.height)
    cameras = PlaybackCameras(played, played.config.fps, size)
    return CameraSource(
        0,
        1,
        sync_threshold=getattr(args, "sync_ms", 10.0) / 1e3,
        timestamps="device",
        capture_factory=cameras.capture,
    )


def _table(pipe: Any, judge: list[float], loop: Any) -> dict[str, Any]:
    summary = pipe.summary()
    return {
        "frames": pipe.frames,
        "hand_frames": {"left": pipe.hand_frames[0], "right": pipe.hand_frames[1]},
        "robots": [c.name for c in loop.pair.configs],
        "max_penetration_mm": round(max(judge, default=0.0) * 1e3, 4),
        "hands_never_seen": [
            s
            for s, n in zip(("left", "right"), pipe.hand_frames, strict=True)
            if n == 0 and pipe.frames
        ],
        "stages_ms": {
            k: {"median": round(s.median * 1e3, 3), "p95": round(s.p95 * 1e3, 3)}
            for k, s in summary.items()
        },
    }


def _print_table(result: dict[str, Any]) -> None:
    print(
        f"{' + '.join(result['robots'])}: {result['frames']} frames, hands seen: left "
        f"{result['hand_frames']['left']}, right {result['hand_frames']['right']}; deepest "
        f"penetration of the commands (within and between the hands) "
        f"{result['max_penetration_mm']:.3f} mm"
    )
    for side, seen in result["hand_frames"].items():
        if seen == 0 and result["frames"]:
            print(f"  note: the {side} hand never appeared; its robot held its start pose")
    print(f"  {'stage':10s} {'median [ms]':>12s} {'p95 [ms]':>10s}")
    for stage, s in result["stages_ms"].items():
        print(f"  {stage:10s} {s['median']:12.2f} {s['p95']:10.2f}")


def _run(pipe: Any, loop: Any, max_frames: int | None = None) -> list[float]:
    """Run the pipeline (to the source's end or ``max_frames``); the deepest penetration
    of each frame's commands (MuJoCo)."""
    worst = []
    for r in pipe.run(max_frames):
        q = [c.q for c in r.command.commands]
        roots = np.stack([c.base_pose for c in r.command.commands])
        worst.append(loop.pair.guard.penetration(q, roots).deepest)
    return worst


def demo_pair(args: argparse.Namespace) -> int:
    """``demo --hands 2``: render -> track -> IK -> robot pair -> simulate -> video."""
    from handbridge.glbackend import select_gl_backend
    from handbridge.outputs import check_output

    select_gl_backend()
    out = None if args.no_video else check_output(args.out, "--out", suffixes=(".mp4",))
    loop = _loop(args)
    try:
        source = _source(args, loop)
        sinks = []
        if out is not None:
            from handbridge.io.video_pair import PairVideoSink

            panel = tuple(int(v) for v in str(args.panel).lower().split("x"))
            sinks.append(PairVideoSink(out, loop.rig, loop.simulation, source.config.fps, panel))  # type: ignore[arg-type]
        pipe = loop.pipeline(source, sinks)
        result = _table(pipe, _run(pipe, loop), loop)
    finally:
        loop.close()
    result["video"] = None if out is None else str(out)
    result["tracker"] = "BimanualTracker (handbridge.vision.bimanual)"

    def text() -> None:
        _print_table(result)
        if out is not None:
            print(f"  video: {out} (left camera with both hands' tips | both robots)")

    print_result(args, result, text)
    return 0


def teleop_pair(args: argparse.Namespace) -> int:
    """``teleop --hands 2``: the two-hand loop on a live (or recorded, or ``--fake-camera``)
    source, shown in the MuJoCo viewer (both robot hands: they share one scene; the clutch
    key holds both) or streamed to a video, and optionally captured (``--record``)."""
    from handbridge.commands.loop_args import check_frames
    from handbridge.glbackend import select_gl_backend
    from handbridge.io.viewer import ViewerSink, has_display
    from handbridge.outputs import check_output
    from handbridge.pipeline_bimanual import PairClutch

    select_gl_backend()
    frames = getattr(args, "frames", None)
    check_frames(frames)
    viewer = args.viewer == "on" or (args.viewer == "auto" and has_display())
    video = None
    if not viewer:
        video = check_output(args.video or "teleop.mp4", "--video", suffixes=(".mp4",))
    if args.record is not None:
        check_output(args.record, "--record", suffixes=(".mcap",), overwrite=False)
    loop = _loop(args)
    sinks: list[Any] = []
    try:
        source = _source(args, loop)
        try:
            if video is None:
                clutch = None if loop.wrists is None else PairClutch(loop.wrists)
                sinks.append(ViewerSink(loop.simulation, clutch=clutch))
            else:
                from handbridge.io.video_pair import PairVideoSink

                sinks.append(PairVideoSink(video, loop.rig, loop.simulation, 30.0))
            if args.record is not None:
                from handbridge.io.capture_pair import PairCaptureSink, open_pair_capture

                sinks.append(PairCaptureSink(open_pair_capture(args.record, loop)))
        except BaseException:
            for sink in sinks:
                sink.close()
            getattr(source, "close", lambda: None)()
            raise
        pipe = loop.pipeline(source, sinks)
        result = _table(pipe, _run(pipe, loop, frames), loop)
    finally:
        loop.close()
    _print_table(result)
    if video is not None:
        print(f"wrote {video}")
    if args.record is not None:
        print(f"captured {args.record}")
    end = pipe.stop_reason or getattr(source, "end_reason", None)
    if end:
        print(f"source ended: {end}")
    return 0


def serve_pair(args: argparse.Namespace, publisher: Any) -> int:
    """``serve --hands 2``: the two-hand loop, both hands' commands published."""
    import time

    from handbridge.remote_pair import PairPublisherSink

    try:
        loop = _loop(args, simulate=False)
        source = _source(args, loop)
    except BaseException:
        publisher.close()
        raise
    print(f"publishing on {publisher.url}" + (" (CURVE)" if publisher.curve else ""), flush=True)
    time.sleep(max(0.0, args.wait))
    sink = PairPublisherSink(publisher)
    try:
        pipe = loop.pipeline(source, [])
        frames = getattr(args, "frames", None)
        worst = []
        for r in pipe.run(frames):
            sink.consume(r)
            q = [c.q for c in r.command.commands]
            roots = np.stack([c.base_pose for c in r.command.commands])
            worst.append(loop.pair.guard.penetration(q, roots).deepest)
        result = _table(pipe, worst, loop)
    finally:
        sent = publisher.sent
        sink.close()
        loop.close()
    result["sent"] = sent

    def text() -> None:
        _print_table(result)
        print(f"published {sent} messages (both hands' commands each frame)")

    print_result(args, result, text, indent=None)
    return 0


def record_pair(args: argparse.Namespace) -> int:
    """``record --hands 2``: the two-hand loop into a capture (per-hand topics)."""
    from handbridge.glbackend import select_gl_backend
    from handbridge.io.capture_pair import PairCaptureSink, open_pair_capture
    from handbridge.outputs import json_text

    select_gl_backend()
    loop = _loop(args)
    try:
        source = _source(args, loop)
        writer = open_pair_capture(args.out, loop, overwrite=bool(args.overwrite))
        pipe = loop.pipeline(source, [PairCaptureSink(writer)])
        result = _table(pipe, _run(pipe, loop), loop)
    finally:
        loop.close()
    result["capture"] = str(args.out)
    if getattr(args, "json", False):
        print(json_text(result, indent=2))
    else:
        _print_table(result)
        print(f"  capture: {args.out} (replay with `handbridge replay {args.out}`)")
    return 0


def replay_pair_capture(args: argparse.Namespace) -> int:
    """``replay`` of a two-hand capture: re-track the images and compare every command;
    with ``--commands-only`` (or a capture without images) step the pair simulation with
    the recorded commands and compare every state."""
    from handbridge.glbackend import select_gl_backend
    from handbridge.io.capture_pair import replay_pair

    select_gl_backend()
    from handbridge.io.capture import CaptureReader

    video = getattr(args, "video", None)
    resimulate = bool(getattr(args, "commands_only", False))
    resimulate = resimulate or CaptureReader(args.capture).summary.image_pairs == 0
    if resimulate:
        from handbridge.io.capture_pair import resimulate_pair

        if video is not None:
            raise ConfigError(
                "--video shows the re-tracked images; with --commands-only (or a capture "
                "without images) leave it out"
            )
        out = resimulate_pair(args.capture)
        what = "both hands' simulated states from the recorded commands"
    elif video is not None:
        from handbridge.io.capture_pair import pair_loop_from_capture
        from handbridge.io.video_pair import PairVideoSink
        from handbridge.outputs import check_output

        check_output(video, "--video", suffixes=(".mp4",))
        loop = pair_loop_from_capture(CaptureReader(args.capture), simulate=True)
        out = replay_pair(
            args.capture, loop=loop, sinks=(PairVideoSink(video, loop.rig, loop.simulation),)
        )
        what = "both hands' commands re-computed from the images"
    else:
        out = replay_pair(args.capture)
        what = "both hands' commands re-computed from the images"
    result = {"capture": str(args.capture), "hands": 2, **out._asdict(), "exact": out.exact}
    result["what"] = what
    text = (
        f"replay {args.capture}: {what}\n"
        f"  {out.matched}/{out.compared} frames reproduced bit-exactly"
        + ("" if out.exact else f"; max |diff| {out.max_abs_difference:.3g}")
    )
    print_result(args, result, text)
    return 0 if out.exact else 1


def export_pair(args: argparse.Namespace) -> int:
    """``export`` of two-hand captures (robomimic HDF5, or LeRobot)."""
    if args.format == "lerobot":
        from handbridge.io.lerobot import LeRobotConfig, export_lerobot

        config = LeRobotConfig(fps=args.fps, task=args.task, videos=not args.no_videos)
        summary: Any = export_lerobot(
            args.captures, args.out, append=args.append, overwrite=args.overwrite, config=config
        )
    else:
        from handbridge.io.export_pair import export_pair_hdf5

        summary = export_pair_hdf5(args.captures, args.out, overwrite=args.overwrite)
    record = {"hands": 2, "out": str(summary.path), "robot": summary.robot}
    n = len(args.captures)
    text = f"exported {n} two-hand capture(s) of {summary.robot} -> {summary.path}"
    print_result(args, record, text)
    return 0


def _pair_sequences(text: str) -> list[str]:
    """``eval --sequences`` with two hands: 'all' or a comma list of bimanual sequences."""
    from handbridge.errors import choices
    from handbridge.render.bimanual_sequences import BIMANUAL_SEQUENCES

    if text == "all":
        return list(BIMANUAL_SEQUENCES)
    out = [p.strip() for p in text.split(",") if p.strip()]
    for name in out:
        if name not in BIMANUAL_SEQUENCES:
            raise ConfigError(
                f"unknown bimanual sequence {name!r} for --hands 2; valid: 'all', "
                f"{choices(BIMANUAL_SEQUENCES)}"
            )
    if not out:
        raise ConfigError("--sequences is empty; valid: 'all' or a comma list")
    return out


def eval_pair(args: argparse.Namespace) -> int:
    """``eval --hands 2``: render the bimanual sequences, track both hands, score each
    hand against its ground truth (`handbridge.evaluation_pair`)."""
    import sys

    from handbridge.commands.vision import check_eval_args
    from handbridge.evaluation_pair import evaluate_pair, format_pair_table
    from handbridge.render.bimanual_sequences import BIMANUAL_PERIOD
    from handbridge.render.source import load_rig
    from handbridge.vision.detector import make_detector

    check_eval_args(args)
    sequences = _pair_sequences(args.sequences)
    methods = ("dtw", "icp") if args.method == "both" else (args.method,)
    detector = make_detector(args.detector)
    rig = load_rig(args.rig)
    rows: list[dict[str, Any]] = []
    errors: dict[str, dict[tuple[str, str], np.ndarray]] = {"left": {}, "right": {}}
    for sequence in sequences:
        for method in methods:
            n = args.frames or round(BIMANUAL_PERIOD[sequence] * 15.0)
            samples: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
            rows.extend(
                evaluate_pair(
                    sequence,
                    method,
                    rig,
                    args.seed,
                    n,
                    args.background,
                    model_fit=args.model_fit,
                    detector=detector,
                    alone=bool(getattr(args, "alone", False)),
                    samples=samples,
                )
            )
            for side, kept in zip(("left", "right"), samples, strict=True):
                errors[side][(sequence, method)] = np.stack(kept) if kept else np.zeros((0, 5, 3))
            if not args.json:
                print("\n".join(format_pair_table(rows[-2:]).splitlines()[2:]), file=sys.stderr)
    if args.report is not None:
        from handbridge.evaluation_pair import write_pair_report

        page = write_pair_report(args.report, rows, errors, format_pair_table(rows))
        print(f"report: {page} (each hand's in left/, right/)", file=sys.stderr)
    print_result(args, {"hands": 2, "sequences": rows}, lambda: _print_pair_eval(rows))
    return 0


def _print_pair_eval(rows: list[dict[str, Any]]) -> None:
    """The text form of ``eval --hands 2``: the table and its units."""
    from handbridge.evaluation_pair import format_pair_table

    print(format_pair_table(rows))
    print(
        "\nunits: per hand (hand 0 the user's left): tip errors [mm] of the tips reported "
        "seen (median, p90; nmeas of them, vis tips visible in both cameras), palm "
        "orientation [deg] and wrist position [mm] (medians, reliable palms), joint angles "
        "[deg] (median, frames with all five tips seen); alone (--alone): the hand's tip50 "
        "with the same motion rendered with it alone, ratio: tip50 / alone; swaps: "
        "frames whose palm lay nearer the other hand's wrist; hid: tips the other hand "
        "hides, flag: of those not reported seen, wrong: reported on the other hand; time "
        "[ms] per stereo pair for both hands (median). The skin table is one-hand only "
        "(--hands 1)."
    )


__all__ = [
    "demo_pair",
    "eval_pair",
    "export_pair",
    "record_pair",
    "replay_pair_capture",
    "serve_pair",
    "teleop_pair",
]
