"""CLI of the vision stage: ``skin train``, ``track`` and ``eval``.

``eval`` renders the thesis's sequences (chapter 6) with `handbridge.render`, tracks them
with `handbridge.vision.HandTracker` (which never sees the ground truth) and scores the
result against the renderer's exact ground truth. The command modules may import the
renderer; the vision package may not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.commands.hand import add_hand_size_options, hand_size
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


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``skin``, ``track`` and ``eval`` to the handbridge parser."""
    skin = sub.add_parser(
        "skin",
        help="skin colour model: train the histogram classifier",
        epilog="example: handbridge skin train --out handbridge/data/skin_default.npz",
    )
    skin_sub = skin.add_subparsers(dest="skin_command", metavar="SKIN_COMMAND")
    train = skin_sub.add_parser(
        "train",
        help="count skin / non-skin colour histograms from labelled images",
        epilog=(
            "examples:\n  handbridge skin train --out handbridge/data/skin_default.npz\n"
            "  handbridge skin train --images imgs/ --masks masks/ --out my_skin.npz"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    train.add_argument("--out", type=Path, default=Path("handbridge/data/skin_default.npz"))
    train.add_argument("--images", type=Path, help="folder of BGR images (instead of renders)")
    train.add_argument(
        "--masks", type=Path, help="folder of masks, same file names (non-zero = skin)"
    )
    train.add_argument("--frames", type=int, default=4, help="rendered frames per condition")
    train.add_argument("--seed", type=int, default=7)
    train.add_argument("--json", action="store_true", help="print the summary as JSON")
    train.set_defaults(func=_skin_train)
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
    track.add_argument("--out", type=Path, required=True, help="output poses.npz")
    track.add_argument("--json", action="store_true", help="print a JSON summary")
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
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames per sequence (default: one full period of the action at 15 fps)",
    )
    ev.add_argument("--background", choices=("plain", "clutter", "distractor"), default="plain")
    ev.add_argument("--no-skin", action="store_true", help="skip the skin segmentation table")
    _model_fit_arguments(ev)
    detector_argument(ev)
    ev.add_argument("--json", action="store_true", help="print the results as JSON")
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
    from handbridge.outputs import atomic_output, check_output, json_text
    from handbridge.vision.skin import SkinModel, precision_recall

    if args.frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {args.frames}")
    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    if (args.images is None) != (args.masks is None):
        raise ConfigError("--images and --masks go together")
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
    with atomic_output(out) as tmp:
        model.save(tmp)
    pr = np.array([precision_recall(model.segment(img), m) for img, m in samples])
    summary = {
        "out": str(out),
        "source": source,
        "prior": model.prior,
        "bins": list(model.bins),
        "train_precision": float(pr[:, 0].mean()),
        "train_recall": float(pr[:, 1].mean()),
    }
    if args.json:
        print(json_text(summary, indent=2))
    else:
        for k, v in summary.items():
            print(f"{k:>16}: {v}")
    return 0


# --------------------------------------------------------------------------- track
def open_stereo_source(left: Path, right: Path, fps: float) -> Any:
    """The frame source of ``--left``/``--right``: two image folders or two videos."""
    from handbridge.io.sources import ImageFolderSource, VideoSource

    if left.is_dir():
        return ImageFolderSource(left, right, fps=fps)
    return VideoSource(left, right)


def observations_to_arrays(
    observations: list[Any], poses: list[Any], model: Any
) -> dict[str, np.ndarray]:
    """Stack observations (and their IK poses) into the ``poses.npz`` arrays."""
    from handbridge.hand import JOINT_NAMES, KEYPOINT_NAMES

    t = len(observations)
    out: dict[str, np.ndarray] = {
        "frame_index": np.array([o.index for o in observations], np.int64),
        "timestamps": np.array([o.timestamp for o in observations]),
        "track_id": np.array([o.track_id for o in observations], np.int64),
        "has_hand": np.array([o.has_hand for o in observations], bool),
        "tips_left": np.stack([o.tips for o in observations]) if t else np.zeros((0, 5, 3)),
        "tips_seen": np.stack([o.tips_seen for o in observations]) if t else np.zeros((0, 5), bool),
        "tips_confidence": np.stack([o.tips_confidence for o in observations])
        if t
        else np.zeros((0, 5)),
        "wrist_pose_left": np.stack([o.palm_pose for o in observations])
        if t
        else np.zeros((0, 4, 4)),
        "palm_reliable": np.array(
            [o.has_hand and "palm_unreliable" not in o.flags for o in observations], bool
        ),
        "palm_confidence": np.array([o.palm_confidence for o in observations]),
        "joint_angles": np.full((t, len(JOINT_NAMES)), np.nan),
        "joint_names": np.array(JOINT_NAMES),
        "keypoint_names": np.array(KEYPOINT_NAMES),
        "keypoints_left": np.full((t, 21, 3), np.nan),
        "ik_residuals": np.full((t, 5), np.nan),
        "time_perception": np.array([o.timings.get("total", np.nan) for o in observations]),
        "tips_source": np.array([o.tips_source for o in observations], dtype="U9").reshape(t, 5),
    }
    for i, p in enumerate(poses):
        if p is None:
            continue
        out["joint_angles"][i] = p.angles
        out["keypoints_left"][i] = model.forward(p)
        out["ik_residuals"][i] = p.residuals
    return out


def solve_pose(model: Any, obs: Any, previous: Any = None) -> Any:
    """The IK pose of an observation, or None without a hand / palm pose / tips."""
    if not obs.has_hand or not np.isfinite(obs.palm_pose).all() or not np.isfinite(obs.tips).all():
        return None
    return model.inverse(obs.tips, obs.palm_pose, previous)


def _track(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from handbridge.outputs import atomic_output, check_output, json_text
    from handbridge.stereo import StereoRig
    from handbridge.vision import HandTracker, SkinModel, TrackerConfig
    from handbridge.vision.detector import make_detector

    if check_hands_args(args) == 2:
        return track_two_hands(args)
    args.side = args.side or "right"
    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    size = hand_size(args, args.side)
    if size.estimate and args.model_fit is None:
        raise ConfigError(
            "--no-model-fit cannot measure the hand's size: give --hand-length or "
            "--hand-profile, or keep the model fit"
        )
    detector = make_detector(args.detector)
    rig = StereoRig.load(args.calib)
    skin = SkinModel.load(args.skin) if args.skin else None
    cfg = TrackerConfig(
        method=args.method,
        side=args.side,
        hand_length=size.hand_length,
        model_fit=args.model_fit is not None,
        model_fit_mode=args.model_fit or "replace",
        estimate_size=size.estimate,
    )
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
    if args.json:
        print(json_text(summary, indent=2))
    else:
        for k, v in summary.items():
            print(f"{k:>22}: {v}")
    return 0


# ---------------------------------------------------------------------------- eval
def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle [deg] of the rotation between two (3, 3) rotations."""
    r = a.T @ b
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def evaluate_sequence(
    sequence: str,
    with_object: bool,
    method: str,
    rig: Any,
    seed: int,
    frames: int,
    background: str = "plain",
    effects: Any = None,
    model_fit: str | None = "replace",
    detector: Any = None,
    samples: list[np.ndarray] | None = None,
) -> dict[str, Any]:
    """Render, track and score one sequence; a dict of the chapter-6 metrics.

    ``model_fit`` ("fill", "palm" or "replace", the default) is the tracker's silhouette
    model fit mode; None turns the fit off. ``detector``: a keypoint detector fused with
    the tracker (`handbridge.vision.detector.make_detector`), or None. ``samples``, when
    given, receives one (5, 3) array per frame: each measured tip's error [m] (left
    camera frame), NaN where the tip was not measured (the plots of
    `handbridge.vision.report`).
    """
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.observation import MEASURED_SOURCES

    kw: dict[str, Any] = {}
    if effects is not None:
        kw["effects"] = effects
    cfg = SyntheticConfig(
        sequence=sequence,
        frames=frames,
        with_object=with_object,
        background=background,  # type: ignore[arg-type]
        seed=seed,
        **kw,
    )
    tracker = HandTracker(
        rig,
        TrackerConfig(
            method=method,  # type: ignore[arg-type]
            side=cfg.side,
            hand_length=cfg.hand_length,
            model_fit=model_fit is not None,
            model_fit_mode=model_fit or "replace",  # type: ignore[arg-type]
        ),
        detector=detector,
    )
    model = tracker.model
    reported_tips = 0
    sources: dict[str, int] = {}
    det_err: list[np.ndarray] = []
    tip_err: list[np.ndarray] = []
    pred_err: list[np.ndarray] = []  # tips reported as predictions (not seen)
    lost_tips = 0
    visible_tips = 0
    palm_err: list[float] = []
    pos_err: list[float] = []
    joint_err: list[np.ndarray] = []
    lost_frames = 0
    palm_unreliable = 0
    times: list[float] = []
    stages: dict[str, list[float]] = {}
    prev = None
    with SyntheticSource(cfg, rig=rig) as src:
        for fr in src:
            truth: Any = fr.truth
            obs = tracker.observe(fr.without_truth())
            times.append(obs.timings.get("total", np.nan))
            for k, v in obs.timings.items():
                stages.setdefault(k, []).append(v)
            vis = truth.visible_left[[4, 8, 12, 16, 20]] & truth.visible_right[[4, 8, 12, 16, 20]]
            visible_tips += int(vis.sum())
            if samples is not None:
                measured = obs.has_hand & obs.tips_seen
                samples.append(np.where(measured[:, None], obs.tips - truth.tips_left, np.nan))
            if not obs.has_hand:
                lost_frames += 1
                lost_tips += int(vis.sum())
                continue
            gt_tips = truth.tips_left
            seen = obs.tips_seen
            lost_tips += int((vis & ~seen).sum())
            reported = np.array([x in MEASURED_SOURCES for x in obs.tips_source])
            reported_tips += int((vis & reported).sum())
            for x in obs.tips_source:
                sources[x] = sources.get(x, 0) + 1
            by_det = np.array([x == "detector" for x in obs.tips_source])
            if by_det.any():
                det_err.append(obs.tips[by_det] - gt_tips[by_det])
            if seen.any():
                tip_err.append(obs.tips[seen] - gt_tips[seen])
            pred = ~seen & ~by_det & np.isfinite(obs.tips).all(axis=1)
            if pred.any():
                pred_err.append(obs.tips[pred] - gt_tips[pred])
            gt_pose = truth.wrist_pose_left
            if "palm_unreliable" in obs.flags or obs.palm_confidence < 0.5:
                palm_unreliable += 1
            elif np.isfinite(obs.palm_pose).all():
                palm_err.append(rotation_error_deg(obs.palm_pose[:3, :3], gt_pose[:3, :3]))
                pos_err.append(float(np.linalg.norm(obs.palm_pose[:3, 3] - gt_pose[:3, 3])))
            pose = solve_pose(model, obs, prev)
            prev = pose or prev
            if pose is not None and seen.all():
                joint_err.append(np.abs(pose.angles - truth.pose.angles))
    e = np.concatenate(tip_err) if tip_err else np.zeros((0, 3))
    d = np.linalg.norm(e, axis=1)
    dp = np.linalg.norm(np.concatenate(pred_err), axis=1) if pred_err else np.zeros(0)
    je = np.concatenate(joint_err) if joint_err else np.zeros(0)
    dd = np.linalg.norm(np.concatenate(det_err), axis=1) if det_err else np.zeros(0)

    def q(a: np.ndarray | list[float], p: float, scale: float = 1.0) -> float | None:
        a = np.asarray(a, dtype=float)
        return float(np.percentile(a, p) * scale) if a.size else None

    return {
        "sequence": sequence + ("+object" if with_object else ""),
        "method": method,
        "frames": len(times),
        "tip_median_mm": q(d, 50, 1e3),
        "tip_p90_mm": q(d, 90, 1e3),
        "tip_x_mm": q(np.abs(e[:, 0]), 50, 1e3),
        "tip_y_mm": q(np.abs(e[:, 1]), 50, 1e3),
        "tip_z_mm": q(np.abs(e[:, 2]), 50, 1e3),
        "tips_measured": len(d),
        "pred_median_mm": q(dp, 50, 1e3),
        "pred_p90_mm": q(dp, 90, 1e3),
        "tips_predicted": len(dp),
        "tips_lost": int(lost_tips),
        "tips_visible": int(visible_tips),
        "tips_reported": int(reported_tips),
        "reported_pct": 100.0 * reported_tips / visible_tips if visible_tips else None,
        "det_median_mm": q(dd, 50, 1e3),
        "tips_detector": len(dd),
        "tip_sources": sources,
        "palm_deg_median": q(palm_err, 50),
        "palm_pos_mm_median": q(pos_err, 50, 1e3),
        "palm_unreliable_frames": int(palm_unreliable),
        "joint_deg_median": q(np.degrees(je), 50),
        "all_five_frames": len(joint_err),
        "frames_lost": int(lost_frames),
        "time_ms_median": q(times, 50, 1e3),
        "stages_ms_median": {k: float(np.median(v) * 1e3) for k, v in stages.items()},
    }


def evaluate_skin(rig: Any, seed: int, frames: int) -> list[dict[str, Any]]:
    """Skin precision/recall on plain, cluttered and illumination-drift renders.

    The tracker runs on each sequence (so its skin model adapts); after each frame its
    current (adapted) model segments the whole left image, scored against the mask.
    ``drift (no adaptation)`` runs the same drift sequence with adaptation off.
    """
    from handbridge.render.effects import SensorEffects
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.skin import precision_recall

    drift = SensorEffects(drift=0.25, white_balance_drift=0.12, drift_period=frames / 15.0 * 2)
    cases = (
        ("plain", "plain", SensorEffects(), True),
        ("clutter", "clutter", SensorEffects(), True),
        ("distractor", "distractor", SensorEffects(), True),
        ("drift + adaptation", "clutter", drift, True),
        ("drift, no adaptation", "clutter", drift, False),
    )
    rows = []
    for k, (name, bg, eff, adapt) in enumerate(cases):
        tones = ("light", "medium", "dark")
        pr = []
        for j, tone in enumerate(tones):
            cfg = SyntheticConfig(
                sequence="waving",
                frames=frames,
                background=bg,  # type: ignore[arg-type]
                effects=eff,
                skin_tone=tone,
                seed=seed + 100 * min(k, 3) + j,  # both drift cases see the same frames
            )
            tracker = HandTracker(rig, TrackerConfig(adapt=adapt))
            with SyntheticSource(cfg, rig=rig) as src:
                for fr in src:
                    tracker.observe(fr.without_truth())
                    seg = tracker.skin[0].segment(fr.left)
                    truth: Any = fr.truth
                    pr.append(precision_recall(seg, np.asarray(truth.mask_left)))
        a = np.array(pr)
        rows.append(
            {
                "condition": name,
                "precision": float(a[:, 0].mean()),
                "recall": float(a[:, 1].mean()),
                "frames": len(a),
                "precision_min": float(a[:, 0].min()),
                "recall_min": float(a[:, 1].min()),
            }
        )
    return rows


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


def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The evaluation table as fixed-width text."""
    cols = [
        ("sequence", "sequence", 20),
        ("method", "meth", 5),
        ("tip_median_mm", "tip50", 6),
        ("tip_p90_mm", "tip90", 6),
        ("tip_x_mm", "x", 5),
        ("tip_y_mm", "y", 5),
        ("tip_z_mm", "z", 5),
        ("tips_lost", "lost", 5),
        ("tips_visible", "vis", 5),
        ("pred_median_mm", "pred50", 6),
        ("tips_predicted", "npred", 5),
        ("reported_pct", "rep%", 5),
        ("det_median_mm", "det50", 6),
        ("tips_detector", "ndet", 5),
        ("palm_deg_median", "palm°", 6),
        ("palm_pos_mm_median", "wrist", 6),
        ("palm_unreliable_frames", "p?", 3),
        ("joint_deg_median", "joint°", 6),
        ("all_five_frames", "5seen", 5),
        ("frames_lost", "flost", 5),
        ("frames", "n", 4),
        ("time_ms_median", "ms", 6),
    ]
    head = " ".join(f"{h:>{w}}" for _, h, w in cols)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(" ".join(f"{_fmt(r.get(k)):>{w}}" for k, _, w in cols))
    return "\n".join(lines)


def _eval(args: argparse.Namespace) -> int:
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import load_rig

    if args.frames is not None and args.frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {args.frames}")
    if args.report is not None:
        from handbridge.vision.report import require_matplotlib

        require_matplotlib()  # before any work
        from handbridge.outputs import check_output

        check_output(args.report, "--report", folder=True)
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
    if args.json:
        from handbridge.outputs import json_text

        print(json_text({"sequences": rows, "skin": skin_rows}, indent=2))
        return 0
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
    return 0
