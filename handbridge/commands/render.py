"""``handbridge render``: synthetic stereo sequences with exact ground truth, to files.

Writes ``DIR/left/%06d.png`` and ``DIR/right/%06d.png`` (or ``DIR/left.mp4`` and
``DIR/right.mp4`` with ``--video``), ``DIR/groundtruth.npz`` and ``DIR/meta.json``. The
output is assembled in a hidden sibling folder and renamed to DIR only when complete, so
an interrupted or failed render never leaves anything that looks finished.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from handbridge.commands.options import CommandHelp, add_command, json_option, seed_option
from handbridge.commands.output import print_result
from handbridge.errors import ConfigError, RenderError

EXAMPLE = """examples:
  handbridge render --sequence pinch_grasp --object --frames 45 --out renders/pinch
  handbridge render --sequence random --frames 300 --side left --hand-length 0.16 \\
      --background clutter --noise 3 --rig handbridge/data/calib/default.yaml --video \\
      --out renders/rnd
  handbridge render --hands 2 --sequence handover --frames 150 --hand-length 0.17 0.19 \\
      --background clutter --out renders/handover
  handbridge render --hands 2 --only-hand right --sequence handover --frames 150 \\
      --hand-length 0.17 0.19 --background clutter --out renders/handover_right_alone
sequences: waving rotating pushing pinch_grasp power_grasp moving_object random
two-hand sequences (--hands 2): wave_and_pinch handover crossing occlusion touching
backgrounds: plain clutter distractor; skin tones: light fair medium tan brown dark,
'#rrggbb' or 'r,g,b' in [0, 1]"""


RENDER_HELP = CommandHelp(
    help="render a synthetic stereo sequence with exact ground truth",
    description=(
        "Render a scripted hand sequence with the rig's two cameras (MuJoCo, offscreen) "
        "and write the images, groundtruth.npz (keypoints, uv, visibility, joint "
        "angles, wrist poses, masks) and meta.json."
    ),
    epilog=EXAMPLE,
)
"""What `handbridge render --help` says."""

EFFECT_OPTIONS: tuple[tuple[str, str, type, str, str], ...] = (
    ("--noise", "noise_sigma", float, "SIGMA", "pixel noise [grey levels]"),
    ("--blur", "motion_blur_samples", int, "S", "motion-blur sub-frames"),
    ("--drift", "drift", float, "DRIFT", "illumination drift amplitude"),
    ("--wb-drift", "white_balance_drift", float, "WB_DRIFT", "white-balance drift amplitude"),
    ("--drop-rate", "drop_rate", float, "DROP_RATE", "probability a pair is dropped"),
    ("--time-offset", "time_offset", float, "S", "right minus left time [s]"),
)
"""The sensor-effect options: flag, the `SensorEffects` field it sets (default 0), type,
metavar, help."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``render`` to the handbridge parser."""
    p = add_command(sub, "render", _render, RENDER_HELP)
    p.add_argument("--sequence", required=True, metavar="NAME", help="the action to render")
    p.add_argument("--frames", required=True, type=int, metavar="N", help="number of frames")
    p.add_argument("--fps", type=float, default=15.0, help="frame rate (default: %(default)s)")
    p.add_argument("--rig", metavar="FILE", help="stereo rig file (default: the default rig)")
    p.add_argument(
        "--hands", type=int, default=1, metavar="N", help="1 or 2 hands in the scene (1)"
    )
    p.add_argument(
        "--hand-length",
        type=float,
        nargs="+",
        default=[0.18],
        metavar="M",
        help="hand length [m] (0.18); with --hands 2 one for both or LEFT RIGHT",
    )
    p.add_argument("--side", default=None, metavar="right|left", help="which hand (right)")
    p.add_argument(
        "--only-hand",
        default=None,
        metavar="left|right",
        help="with --hands 2: render only this hand of the two-hand motion (one-hand files)",
    )
    p.add_argument(
        "--hand-sides",
        nargs=2,
        default=None,
        metavar=("SIDE0", "SIDE1"),
        help="with --hands 2: the hand model in each slot (left right); e.g. right right "
        "to test two hands of one side",
    )
    p.add_argument("--skin-tone", default="medium", metavar="TONE", help="skin tone (medium)")
    p.add_argument(
        "--background", default="plain", metavar="KIND", help="plain|clutter|distractor (plain)"
    )
    p.add_argument(
        "--object",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="perform the action with its object (not for waving, random)",
    )
    for flag, field, kind, metavar, text in EFFECT_OPTIONS:
        p.add_argument(flag, dest=field, type=kind, default=kind(0), metavar=metavar, help=text)
    p.add_argument("--no-masks", action="store_true", help="skip hand masks (faster)")
    seed_option(p, "random seed (default: %(default)s)")
    p.add_argument("--video", action="store_true", help="write left.mp4/right.mp4, not PNGs")
    p.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    json_option(p, "print a JSON summary")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def _staging_dir(out: Path, overwrite: bool) -> Path:
    """A fresh hidden sibling of ``out`` to assemble the render in."""
    if out.exists() and not out.is_dir():
        raise RenderError(f"output {str(out)!r} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise RenderError(f"output folder {str(out)!r} is not empty; pass --overwrite")
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    except OSError as exc:
        raise RenderError(
            f"output folder {str(out)!r} is not writable ({exc.strerror or exc})"
        ) from None


def _publish(staging: Path, out: Path) -> None:
    """Move the finished render into place (an existing DIR is replaced)."""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        out.rename(old)
    staging.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _check_hands(args: argparse.Namespace) -> int:
    """The number of hands, after checking the options that go with it (before any work).

    Raises:
        ConfigError: naming the bad value and the valid ones.
    """
    from handbridge.hand.joints import HAND_SIDES
    from handbridge.render.bimanual_sequences import BIMANUAL_OBJECT, BIMANUAL_SEQUENCES

    hands = args.hands
    if hands not in (1, 2):
        raise ConfigError(f"--hands must be one of 1, 2; got {hands}")
    lengths = args.hand_length
    if hands == 1:
        if args.sequence in BIMANUAL_SEQUENCES:
            raise ConfigError(
                f"sequence {args.sequence!r} is a two-hand sequence: pass --hands 2 "
                f"(two-hand sequences: {', '.join(BIMANUAL_SEQUENCES)})"
            )
        if args.only_hand is not None:
            raise ConfigError("--only-hand picks one hand of a two-hand sequence: pass --hands 2")
        if len(lengths) != 1:
            raise ConfigError(f"--hand-length takes one length with --hands 1; got {lengths}")
        if args.hand_sides is not None:
            raise ConfigError("--hand-sides is for two hands: pass --hands 2 (or --side)")
        return 1
    if args.side is not None:
        raise ConfigError(
            f"--side {args.side} is for one hand; with --hands 2 the hands are "
            f"{', '.join(HAND_SIDES)} (hand 0 the user's left)"
        )
    if args.object:
        raise ConfigError(
            "--object is for one hand; two-hand sequences bring their own objects ("
            + ", ".join(f"{k}: {v}" for k, v in BIMANUAL_OBJECT.items())
            + ")"
        )
    if len(lengths) not in (1, 2):
        raise ConfigError(
            f"--hand-length takes 1 (both hands) or 2 lengths (left right); got {lengths}"
        )
    for side in args.hand_sides or ():
        if side not in HAND_SIDES:
            raise ConfigError(
                f"--hand-sides takes sides, each one of {', '.join(HAND_SIDES)}; got {side!r}"
            )
    if args.only_hand is not None and args.only_hand not in HAND_SIDES:
        raise ConfigError(
            f"--only-hand must be one of {', '.join(HAND_SIDES)}; got {args.only_hand!r}"
        )
    return 2


def _render(args: argparse.Namespace) -> int:
    hands = _check_hands(args)
    from handbridge.glbackend import select_gl_backend

    backend = select_gl_backend()

    import cv2
    import numpy as np
    from tqdm import tqdm

    from handbridge.hand.joints import HAND_SIDES
    from handbridge.outputs import check_output, json_text
    from handbridge.render.bimanual import BimanualConfig, BimanualSource, BimanualTruth
    from handbridge.render.effects import SensorEffects
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.render.truth import HANDS_NPZ_KEYS, NPZ_KEYS, GroundTruth, GroundTruthWriter

    out = check_output(args.out, "--out", folder=True)
    effects = SensorEffects(**{field: getattr(args, field) for _, field, *_ in EFFECT_OPTIONS})
    scene: dict[str, Any] = {  # what one hand and two share
        "sequence": args.sequence,
        "frames": args.frames,
        "fps": args.fps,
        "skin_tone": args.skin_tone,
        "background": args.background,
        "effects": effects,
        "seed": args.seed,
        "masks": not args.no_masks,
    }
    config: SyntheticConfig | BimanualConfig
    source: SyntheticSource | BimanualSource
    if hands == 1:
        config = SyntheticConfig(
            **scene,
            with_object=args.object,
            side=args.side or "right",
            hand_length=args.hand_length[0],
        )
        source = SyntheticSource(config, rig=args.rig)
        npz_keys = NPZ_KEYS
    else:
        lengths = args.hand_length * 2 if len(args.hand_length) == 1 else args.hand_length
        hand_sides: Any = tuple(args.hand_sides or HAND_SIDES)
        config = BimanualConfig(
            **scene, hand_lengths=tuple(lengths), only_hand=args.only_hand, sides=hand_sides
        )
        source = BimanualSource(config, rig=args.rig)
        npz_keys = NPZ_KEYS if args.only_hand else HANDS_NPZ_KEYS
    staging = _staging_dir(out, args.overwrite)
    try:
        truths = GroundTruthWriter(staging)  # masks streamed to disk, not held
        truths.sides = source.hand_sides if isinstance(source, BimanualSource) else ()
        writers: list[Any] = []
        rig = source.rig
        if args.video:
            fourcc = cv2.VideoWriter.fourcc(*"mp4v")
            for name, cam in (("left", rig.left), ("right", rig.right)):
                w = cv2.VideoWriter(
                    str(staging / f"{name}.mp4"), fourcc, args.fps, (cam.width, cam.height)
                )
                if not w.isOpened():
                    raise RenderError(f"cannot open an MP4 writer for {name}.mp4 (OpenCV/FFmpeg)")
                writers.append(w)
        else:
            (staging / "left").mkdir()
            (staging / "right").mkdir()
        png = [cv2.IMWRITE_PNG_COMPRESSION, 1]
        pending: deque[tuple[Path, Future[bool]]] = deque()

        def drain(keep: int) -> None:
            while len(pending) > keep:
                path, done = pending.popleft()
                if not done.result():
                    raise RenderError(f"cannot write {path}")

        # PNG encoding (which releases the GIL) overlaps with rendering the next frame.
        with (
            ThreadPoolExecutor(max_workers=2) as pool,
            source,
            tqdm(
                total=len(source),
                unit="frame",
                desc=f"render {config.sequence}",
                disable=args.no_progress,
                file=sys.stderr,
            ) as bar,
        ):
            for frame in source:
                if writers:
                    writers[0].write(frame.left)
                    writers[1].write(frame.right)
                else:
                    for name, image in (("left", frame.left), ("right", frame.right)):
                        path = staging / name / f"{frame.index:06d}.png"
                        pending.append((path, pool.submit(cv2.imwrite, str(path), image, png)))
                    drain(keep=8)
                if isinstance(frame.truth, BimanualTruth):
                    truths.add(frame.truth.hands, frame.truth.extras())
                elif isinstance(frame.truth, GroundTruth):
                    truths.add(frame.truth)
                else:
                    raise RenderError(f"frame {frame.index} carries no ground truth")
                bar.update(1)
            drain(keep=0)
        for w in writers:
            w.release()
        if not len(truths):
            raise RenderError("every frame was dropped (lower --drop-rate); nothing to write")
        truths.write(staging / "groundtruth.npz")
        meta = source.metadata()
        meta["gl_backend"] = backend
        meta["images"] = "video" if args.video else "png"
        meta["npz_keys"] = {
            k: v for k, v in npz_keys.items() if config.masks or not k.startswith("mask")
        }
        (staging / "meta.json").write_text(json_text(meta, indent=2) + "\n")
        _publish(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    summary = {
        "out": str(out),
        "frames": len(truths),
        "dropped": int(np.count_nonzero(source.dropped)),
        "sequence": config.sequence,
        "object": None if source.motion.scene_object is None else source.motion.scene_object.kind,
        "images": "video" if args.video else "png",
    }
    if args.hands != 1:
        summary["hands"] = 1 if args.only_hand else 2
    text = (
        f"wrote {summary['frames']} stereo frames of {config.sequence!r} to {out} "
        f"({summary['images']}, groundtruth.npz, meta.json)"
    )
    print_result(args, summary, text, indent=None)
    return 0
