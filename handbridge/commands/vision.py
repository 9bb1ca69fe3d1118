"""CLI of the vision stage: ``skin train``, ``track`` and ``eval``.

``eval`` renders the thesis's sequences (chapter 6), tracks and scores them with
`handbridge.evaluation` and prints the tables.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.commands.hand import HandSize, add_hand_size_options, hand_size
from handbridge.commands.options import (
    CommandHelp,
    add_command,
    json_option,
    out_option,
    seed_option,
)
from handbridge.commands.output import key_values, print_result
from handbridge.commands.track_hands import check_hands_args, hands_argument, track_two_hands
from handbridge.errors import ConfigError, choices

TRAIN_TONES = ("light", "fair", "medium", "tan", "brown", "dark")
TRAIN_BACKGROUNDS = ("plain", "clutter")
EVAL_SEQUENCES: tuple[tuple[str, bool], ...] = (
    ("waving", False),
    ("rotating", False),
    ("rotating", True),
    ("pushing", False),
    ("pushing", True),
    ("pinch_grasp", False),
    ("pinch_grasp", True),
    ("power_grasp", False),
    ("power_grasp", True),
    ("moving_object", False),
    ("moving_object", True),
)
"""The thesis's six actions with and without object (waving without only)."""


TRAIN_HELP = CommandHelp(
    help="count skin / non-skin colour histograms from labelled images",
    epilog=(
        "examples:\n  handbridge skin train --out handbridge/data/skin_default.npz \\\n"
        "      --video ../shared/data/human_hand_video.mp4 --video-weight 0.1\n"
        "  handbridge skin train --images imgs/ --masks masks/ --out my_skin.npz"
    ),
)
"""What `handbridge skin train --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``skin``, ``track`` and ``eval`` to the handbridge parser."""
    skin = sub.add_parser(
        "skin",
        help="skin colour model: train the histogram classifier",
        epilog="example: handbridge skin train --out handbridge/data/skin_default.npz",
    )
    skin_sub = skin.add_subparsers(dest="skin_command", metavar="SKIN_COMMAND")
    train = add_command(skin_sub, "train", _skin_train, TRAIN_HELP)
    train.add_argument("--out", type=Path, default=Path("handbridge/data/skin_default.npz"))
    train.add_argument("--images", type=Path, help="folder of BGR images (instead of renders)")
    train.add_argument(
        "--masks", type=Path, help="folder of masks, same file names (non-zero = skin)"
    )
    train.add_argument(
        "--video",
        type=Path,
        help="a real hand video: its frames, labelled by the keypoint detector (skin on the "
        "palm and fingers, non-skin well outside the hand), join the renders (needs the "
        "detector: python -m handbridge.vision.detector install)",
    )
    train.add_argument(
        "--video-split",
        default="even",
        help="which video frames train ('even', 'odd', 'first', 'second' half, 'all'); "
        "the others are held out and scored",
    )
    train.add_argument(
        "--video-weight",
        type=float,
        default=0.1,
        help="share of the histograms' mass from the video's frames (0..1)",
    )
    train.add_argument("--frames", type=int, default=4, help="rendered frames per condition")
    seed_option(train, default=7)
    json_option(train)
    skin.set_defaults(func=lambda a: (skin.print_help(), 2)[1])

    track = sub.add_parser(
        "track",
        help="track a hand in stereo images or videos, write poses.npz",
        epilog="example: handbridge track --left run/left --right run/right "
        "--calib handbridge/data/calib/default.yaml --out poses.npz",
    )
    track.add_argument("--left", type=Path, required=True, help="left image folder or video")
    track.add_argument("--right", type=Path, required=True, help="right image folder or video")
    track.add_argument("--calib", type=Path, required=True, help="stereo rig file (OpenCV YAML)")
    track.add_argument("--method", choices=("dtw", "icp"), default="dtw")
    track.add_argument(
        "--side", choices=("right", "left"), default=None, help="the hand (default: right)"
    )
    hands_argument(track)
    add_hand_size_options(track)
    track.add_argument("--skin", type=Path, help="skin model .npz (default: the shipped one)")
    track.add_argument("--fps", type=float, default=15.0, help="frame rate of image folders")
    out_option(track, "output poses.npz")
    json_option(track, "print a JSON summary")
    _model_fit_arguments(track)
    detector_argument(track)
    track.set_defaults(func=_track)

    ev = sub.add_parser(
        "eval",
        help="render the thesis sequences, track them and score against ground truth",
        epilog="example: handbridge eval --sequences waving,power_grasp --method both",
    )
    ev.add_argument(
        "--sequences",
        default="all",
        help="'all' or comma list, e.g. power_grasp,power_grasp+object",
    )
    ev.add_argument("--method", choices=("dtw", "icp", "both"), default="both")
    ev.add_argument("--rig", type=Path, help="rig file (default: the shipped default rig)")
    seed_option(ev)
    ev.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames per sequence (default: one full period of the action at 15 fps)",
    )
    ev.add_argument("--background", choices=("plain", "clutter", "distractor"), default="plain")
    ev.add_argument("--no-skin", action="store_true", help="skip the skin segmentation table")
    hands_argument(ev)
    ev.add_argument(
        "--alone",
        action="store_true",
        help="with --hands 2: also track each hand of the same motion rendered alone (ratio)",
    )
    _model_fit_arguments(ev)
    detector_argument(ev)
    json_option(ev, "print the results as JSON")
    ev.add_argument(
        "--report",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write PNG plots and an HTML page (the [report] extra: matplotlib)",
    )
    ev.set_defaults(func=_eval)


def detector_argument(parser: argparse.ArgumentParser) -> None:
    """``--detector auto|mediapipe|none`` (writes ``detector``)."""
    from handbridge.vision.detector.factory import DETECTORS

    parser.add_argument(
        "--detector",
        choices=DETECTORS,
        default="auto",
        help="learned keypoint detector fused with the tracker: 'auto' (MediaPipe Hands "
        "when the [vision] extra and its models are installed, else none), 'mediapipe' "
        "(required), 'none' (the contour tracker and model fit alone)",
    )


def _model_fit_arguments(parser: argparse.ArgumentParser) -> None:
    """``--model-fit [MODE]`` and ``--no-model-fit`` (both write ``model_fit``)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--model-fit",
        nargs="?",
        const="replace",
        default="replace",
        choices=("fill", "palm", "replace"),
        metavar="MODE",
        help="silhouette model fit (TrackerConfig.model_fit, on by default), MODE "
        "'replace' (default: tips and palm from the fit every frame), 'fill' (only "
        "unmeasured tips and unreliable palms), 'palm' (fill, and the palm from the fit)",
    )
    group.add_argument(
        "--no-model-fit",
        dest="model_fit",
        action="store_const",
        const=None,
        help="turn the model fit off: the contour-curvature tracker alone",
    )


# ---------------------------------------------------------------------------- skin
def _read_folder_pairs(images: Path, masks: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    import cv2

    from handbridge.errors import SourceError

    if not images.is_dir() or not masks.is_dir():
        raise SourceError(f"--images {str(images)!r} and --masks {str(masks)!r} must be folders")
    exts = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
    out = []
    for p in sorted(q for q in images.iterdir() if q.suffix.lower() in exts):
        mp = next(
            (masks / (p.stem + e) for e in (p.suffix, ".png") if (masks / (p.stem + e)).is_file()),
            None,
        )
        if mp is None:
            raise SourceError(f"no mask for image {p.name!r} in {str(masks)!r}")
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        m = cv2.imread(str(mp), cv2.IMREAD_GRAYSCALE)
        if img is None or m is None:
            raise SourceError(f"cannot read {p.name!r} or its mask")
        out.append((img, m > 0))
    if not out:
        raise SourceError(f"no images in {str(images)!r}")
    return out


def render_training_samples(frames: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Labelled (image, hand mask) pairs rendered across skin tones, backgrounds, drift."""
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.effects import SensorEffects
    from handbridge.render.source import SyntheticConfig, SyntheticSource

    samples: list[tuple[np.ndarray, np.ndarray]] = []
    k = 0
    for tone in TRAIN_TONES:
        for bg in TRAIN_BACKGROUNDS:
            k += 1
            eff = SensorEffects(
                noise_sigma=2.0,
                drift=0.15,
                white_balance_drift=0.06,
                drift_period=frames / 15.0 * 2,
            )
            cfg = SyntheticConfig(
                sequence="random",
                frames=frames,
                skin_tone=tone,
                background=bg,  # type: ignore[arg-type]
                effects=eff,
                seed=seed * 1000 + k,
            )
            with SyntheticSource(cfg) as src:
                for fr in src:
                    t: Any = fr.truth
                    samples.append((fr.left, np.asarray(t.mask_left)))
                    samples.append((fr.right, np.asarray(t.mask_right)))
    return samples


def _skin_train(args: argparse.Namespace) -> int:
    from handbridge.commands.loop_args import check_frames
    from handbridge.outputs import atomic_output, check_output
    from handbridge.vision.skin import SkinModel, precision_recall

    check_frames(args.frames)
    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    if (args.images is None) != (args.masks is None):
        raise ConfigError("--images and --masks go together")
    real = _real_frames(args) if args.video is not None else None
    if args.images is not None:
        samples = _read_folder_pairs(args.images, args.masks)
        source = f"{len(samples)} labelled images from {args.images}"
    else:
        samples = render_training_samples(args.frames, args.seed)
        source = (
            f"{len(samples)} rendered images: {len(TRAIN_TONES)} skin tones x "
            f"{len(TRAIN_BACKGROUNDS)} backgrounds, sequence 'random', seed {args.seed}"
        )
    model = SkinModel.train(samples)
    pr = np.array([precision_recall(model.segment(img), m) for img, m in samples])
    summary: dict[str, Any] = {}
    if real is not None:
        from handbridge.vision.skin_real import blend, count_video, score_frames

        detector, train_idx, held = real
        counts = count_video(args.video, detector, train_idx, model.bins)
        model = blend(model, counts, args.video_weight)
        source += (
            f"; {counts.frames} frames of {args.video} ({args.video_split} split, "
            f"{counts.missed} without a detected hand), weight {args.video_weight}"
        )
        if len(held):
            from handbridge.vision.skin_real import label_frames

            score = score_frames([model], list(label_frames(args.video, detector, held)))[0]
            summary["heldout_frames"] = score.frames
            summary["heldout_precision"] = score.precision
            summary["heldout_recall"] = score.recall
        pr = np.array([precision_recall(model.segment(img), m) for img, m in samples])
    with atomic_output(out) as tmp:
        model.save(tmp)
    summary = {
        "out": str(out),
        "source": source,
        "prior": model.prior,
        "bins": list(model.bins),
        "train_precision": float(pr[:, 0].mean()),
        "train_recall": float(pr[:, 1].mean()),
        **summary,
    }
    print_result(args, summary, key_values(summary, 16))
    return 0


def _real_frames(args: argparse.Namespace) -> tuple[Any, np.ndarray, np.ndarray]:
    """``skin train --video``: checked before any work; the detector and the video's
    training and held-out frame numbers."""
    from handbridge.errors import SourceError
    from handbridge.vision.detector import make_detector
    from handbridge.vision.skin_real import SPLITS, split_frames, video_frame_count

    if args.video_split not in SPLITS:
        raise ConfigError(f"--video-split {args.video_split!r} unknown; valid: {choices(SPLITS)}")
    if not 0.0 <= args.video_weight <= 1.0:
        raise ConfigError(f"--video-weight must be in [0, 1], got {args.video_weight}")
    if not args.video.is_file():
        raise SourceError(f"--video {str(args.video)!r} does not exist")
    detector = make_detector("mediapipe")
    train_idx, held = split_frames(video_frame_count(args.video), args.video_split)
    return detector, train_idx, held


# --------------------------------------------------------------------------- track
def open_stereo_source(left: Path, right: Path, fps: float) -> Any:
    """The frame source of ``--left``/``--right``: two image folders or two videos."""
    from handbridge.io.sources import ImageFolderSource, VideoSource

    if left.is_dir():
        return ImageFolderSource(left, right, fps=fps)
    return VideoSource(left, right)


def tracking_inputs(args: argparse.Namespace, size: HandSize, whose: str) -> tuple[Any, Any, Any]:
    """The detector, rig and skin model that ``track`` reads for one hand or two.

    Raises:
        ConfigError: ``--no-model-fit`` where the size is to be measured (``whose``: the
            hand's or the hands').
    """
    from handbridge.stereo import StereoRig
    from handbridge.vision import SkinModel
    from handbridge.vision.detector import make_detector

    if size.estimate and args.model_fit is None:
        raise ConfigError(
            f"--no-model-fit cannot measure the {whose} size: give --hand-length or "
            "--hand-profile, or keep the model fit"
        )
    detector = make_detector(args.detector)
    rig = StereoRig.load(args.calib)
    skin = SkinModel.load(args.skin) if args.skin else None
    return detector, rig, skin


def tracker_config(args: argparse.Namespace, size: HandSize, **fields: Any) -> Any:
    """The `TrackerConfig` of ``track``'s options and the hand ``size`` (and ``fields``)."""
    from handbridge.vision import TrackerConfig

    return TrackerConfig(
        method=args.method,
        hand_length=size.hand_length,
        model_fit=args.model_fit is not None,
        model_fit_mode=args.model_fit or "replace",
        estimate_size=size.estimate,
        **fields,
    )


def _track(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from handbridge.hand.stage import solve_pose
    from handbridge.io.pose_arrays import observations_to_arrays
    from handbridge.outputs import atomic_output, check_output
    from handbridge.vision import HandTracker

    if check_hands_args(args) == 2:
        return track_two_hands(args)
    args.side = args.side or "right"
    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    size = hand_size(args, args.side)
    detector, rig, skin = tracking_inputs(args, size, "hand's")
    cfg = tracker_config(args, size, side=args.side)
    tracker = HandTracker(rig, cfg, skin=skin, model=size.model, detector=detector)
    observations, poses = [], []
    prev = None
    with open_stereo_source(args.left, args.right, args.fps) as source:
        for frame in tqdm(source, desc="track", unit="frame", disable=args.json, file=sys.stderr):
            obs = tracker.observe(frame.without_truth())
            pose = solve_pose(tracker.model, obs, prev)
            prev = pose or prev
            observations.append(obs)
            poses.append(pose)
    arrays = observations_to_arrays(observations, poses, tracker.model)
    with atomic_output(out) as tmp:
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
    n = len(observations)
    summary = {
        "frames": n,
        "frames_with_hand": int(arrays["has_hand"].sum()),
        "all_tips_seen": int(arrays["tips_seen"].all(axis=1).sum()),
        "median_perception_ms": float(np.nanmedian(arrays["time_perception"]) * 1e3) if n else None,
        "hand_length_m": tracker.model.hand_length,
        "hand_size": "measured" if size.estimate else "profile" if size.profile else "given",
        "method": args.method,
        "out": str(out),
    }
    print_result(args, summary, key_values(summary, 22))
    return 0


# ---------------------------------------------------------------------------- eval
def _parse_sequences(text: str) -> list[tuple[str, bool]]:
    if text == "all":
        return list(EVAL_SEQUENCES)
    valid = {s + ("+object" if o else ""): (s, o) for s, o in EVAL_SEQUENCES}
    out = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        if part not in valid:
            raise ConfigError(f"unknown sequence {part!r}; valid: 'all', {choices(valid)}")
        out.append(valid[part])
    if not out:
        raise ConfigError("--sequences is empty; valid: 'all' or a comma list")
    return out


def check_eval_args(args: argparse.Namespace) -> None:
    """``eval``'s ``--frames`` and ``--report`` checked before any work (one or two hands).

    Raises:
        ConfigError: --frames < 1, matplotlib missing for --report (names the extra), a
            --report path that is not a usable folder.
    """
    from handbridge.commands.loop_args import check_frames

    check_frames(args.frames)
    if args.report is not None:
        from handbridge.outputs import check_output
        from handbridge.vision.report import require_matplotlib

        require_matplotlib()
        check_output(args.report, "--report", folder=True)


def _eval(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    if check_hands_args(args) == 2:
        from handbridge.commands.bimanual import eval_pair

        return eval_pair(args)
    if args.alone:
        raise ConfigError("--alone compares each of two hands with it alone; give --hands 2")
    from handbridge.evaluation import evaluate_sequence, evaluate_skin, format_table
    from handbridge.render.source import load_rig

    check_eval_args(args)
    from handbridge.render.sequences import PERIOD
    from handbridge.vision.detector import make_detector

    seqs = _parse_sequences(args.sequences)
    methods = ("dtw", "icp") if args.method == "both" else (args.method,)
    detector = make_detector(args.detector)
    rig = load_rig(args.rig)
    rows = []
    errors: dict[tuple[str, str], np.ndarray] = {}
    for s, o in seqs:
        for m in methods:
            n = args.frames or round(PERIOD.get(s, 4.0) * 15.0)
            samples: list[np.ndarray] = []
            rows.append(
                evaluate_sequence(
                    s,
                    o,
                    m,
                    rig,
                    args.seed,
                    n,
                    args.background,
                    model_fit=args.model_fit,
                    detector=detector,
                    samples=samples,
                )
            )
            errors[(rows[-1]["sequence"], m)] = (
                np.stack(samples) if samples else np.zeros((0, 5, 3))
            )
            if not args.json:
                print(format_table(rows[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
    skin_rows = [] if args.no_skin else evaluate_skin(rig, args.seed, min(args.frames or 20, 20))
    if args.report is not None:
        from handbridge.vision.report import write_report

        page = write_report(args.report, rows, errors, format_table(rows))
        print(f"report: {page}", file=sys.stderr)
    print_result(args, {"sequences": rows, "skin": skin_rows}, lambda: _print_eval(rows, skin_rows))
    return 0


def _print_eval(rows: list[dict[str, Any]], skin_rows: list[dict[str, Any]]) -> None:
    """The text form of ``eval``: the table, its units, the skin table."""
    from handbridge.evaluation import format_table

    print(format_table(rows))
    print(
        "\nunits: tip errors [mm] (x, y, z: median |error| per axis, left camera frame; "
        "pred50: median error of the tips reported as predictions, not seen, npred of them; "
        "rep%: visible tips reported by the contour, the fit or the detector; det50: median "
        "error of the tips whose value comes from the detector, ndet of them), "
        "palm orientation and joint angles [deg] (medians; palm and wrist on frames with a "
        "reliable palm, p? = frames whose palm was only coarse or predicted; joints on frames "
        "with all five tips seen), wrist position [mm], time [ms] per stereo pair (median)"
    )
    st: dict[str, list[float]] = {}
    for r in rows:
        for k, v in r["stages_ms_median"].items():
            st.setdefault(k, []).append(v)
    print("per-stage median [ms]: " + ", ".join(f"{k} {np.median(v):.2f}" for k, v in st.items()))
    if skin_rows:
        print("\nskin segmentation (left images, mean over frames and three skin tones)")
        print(
            f"{'condition':>22} {'precision':>9} {'recall':>7} {'p_min':>6} {'r_min':>6} {'n':>4}"
        )
        for r in skin_rows:
            print(
                f"{r['condition']:>22} {r['precision']:9.3f} {r['recall']:7.3f} "
                f"{r['precision_min']:6.3f} {r['recall_min']:6.3f} {r['frames']:4d}"
            )
