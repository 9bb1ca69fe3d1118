"""``handbridge hand ...``: the human hand model and its inverse kinematics."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

from handbridge.commands.groups import command_group
from handbridge.commands.options import (
    CommandHelp,
    add_command,
    json_option,
    out_option,
    side_option,
)
from handbridge.commands.output import print_result

_IK_EXAMPLE = """\
example:
  handbridge hand ik --keypoints ../shared/data/human_hand_keypoints_right.npy \\
      --out angles.npz --json

The keypoint file holds a (T, 21, 3) float array [m] in MediaPipe order (or (21, 3));
frames with a non-finite value are skipped (valid = false in the output). Without
--hand-length the model is fitted to the keypoints first (--fit, default: segments).
The .npz holds angles (T, 20) [rad], joint_names, residuals (T, 5) [m], clamped (T, 5),
joint_clamped (T, 20), palm_poses (T, 4, 4) hand_to_ref, valid (T,), and the model's
hand_length [m], link_lengths (5, 3) [m], base_positions (5, 3) [m] and limits (20, 2).
In the summary, range_violations counts per joint the frames whose unclamped solution lay
beyond the joint's range (the joint was held at the limit); angles_outside_limits checks
the returned angles (always 0).
"""

_MODEL_EXAMPLE = """\
example:
  handbridge hand model --hand-length 0.19 --json
  handbridge hand model --hand-profile my_hand.yaml
"""

_CALIBRATE_EXAMPLE = """\
example:
  handbridge hand calibrate --left run/left --right run/right \\
      --calib calib/default.yaml --out my_hand.yaml

Hold the open hand, fingers apart, before both cameras for about two seconds (60 frames
at 30 fps); turning it a little helps. The hand's length is measured on every frame by
refitting the silhouette model fit at a few scales (handbridge.vision.hand_size); the
profile holds the median, its spread (median absolute deviation) and the frames used.
Use it with `handbridge track --hand-profile my_hand.yaml` (also teleop, demo, record,
serve). Without a profile or --hand-length those commands measure the size online.
"""


IK_HELP = CommandHelp(
    help="joint angles for a keypoint file",
    description="Closed-form IK (thesis eq. 4.11) for every frame of a keypoint file.",
    epilog=_IK_EXAMPLE,
)
"""What `handbridge hand ik --help` says."""

MODEL_HELP = CommandHelp(
    help="print the hand model's geometry and ranges",
    description="Print the hand model: link lengths, finger bases, joint ranges.",
    epilog=_MODEL_EXAMPLE,
)
"""What `handbridge hand model --help` says."""

CALIBRATE_HELP = CommandHelp(
    help="measure the user's hand profile (size) from a short open-hand clip",
    description="Measure a hand profile (hand length) from a stereo clip of the open "
    "hand, for --hand-profile.",
    epilog=_CALIBRATE_EXAMPLE,
)
"""What `handbridge hand calibrate --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``hand ik`` and ``hand model`` to the handbridge parser."""
    _, hsub = command_group(
        sub,
        "hand",
        dest="hand_command",
        metavar="SUBCOMMAND",
        help="human hand model and closed-form IK",
        description="The human hand model (thesis 4.1) and its closed-form inverse kinematics.",
        epilog="example: handbridge hand ik --keypoints kp.npy --out angles.npz --json",
    )

    ik = add_command(hsub, "ik", _ik, IK_HELP)
    ik.add_argument("--keypoints", required=True, type=Path, help="(T, 21, 3) .npy file [m]")
    out_option(ik, "output .npz file")
    _model_options(ik)
    size = ik.add_mutually_exclusive_group()
    size.add_argument("--hand-length", type=float, help="use this hand length [m], no fit")
    size.add_argument(
        "--fit",
        choices=("scale", "segments"),
        default="segments",
        help="fit the model to the keypoints: one scale, or every segment (default)",
    )
    ik.add_argument(
        "--tip-only",
        action="store_true",
        help="abduction from the fingertip alone (the thesis), not the finger's plane",
    )
    json_option(ik)

    model = add_command(hsub, "model", _model, MODEL_HELP)
    _model_options(model)
    msize = model.add_mutually_exclusive_group()
    msize.add_argument("--hand-length", type=float, help="hand length [m] (default 0.18)")
    msize.add_argument(
        "--hand-profile", type=Path, metavar="YAML", help="a profile from `hand calibrate`"
    )
    json_option(model, "print as JSON")

    cal = add_command(hsub, "calibrate", _calibrate, CALIBRATE_HELP)
    cal.add_argument("--left", type=Path, required=True, help="left image folder or video")
    cal.add_argument("--right", type=Path, required=True, help="right image folder or video")
    cal.add_argument("--calib", type=Path, required=True, help="stereo rig file (OpenCV YAML)")
    out_option(cal, "profile to write (.yaml)")
    side_option(cal)
    cal.add_argument("--fps", type=float, default=30.0, help="frame rate of image folders")
    cal.add_argument("--skin", type=Path, help="skin model .npz (default: the shipped one)")
    json_option(cal, "print the result as JSON")


class HandSize(NamedTuple):
    """What ``--hand-length`` / ``--hand-profile`` ask for.

    Attributes:
        hand_length: [m] the starting (or fixed) hand length.
        model: the profile's `HandModel`, or None (the anthropometric one).
        estimate: measure the size online (neither option given).
        profile: the profile file, or None.
        finger_scales: (5,) the profile's per-finger link factors (ones without one).
    """

    hand_length: float
    model: Any
    estimate: bool
    profile: Path | None
    finger_scales: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)


def add_hand_size_options(p: argparse.ArgumentParser) -> None:
    """``--hand-length M`` and ``--hand-profile YAML`` (exclusive); neither: measured."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--hand-length",
        type=float,
        default=None,
        metavar="M",
        help="the hand's length [m], wrist to middle fingertip (default: measured online)",
    )
    g.add_argument(
        "--hand-profile",
        type=Path,
        default=None,
        metavar="YAML",
        help="the hand's profile, from `handbridge hand calibrate`",
    )


def hand_size(args: argparse.Namespace, side: str) -> HandSize:
    """Read ``--hand-length`` / ``--hand-profile`` (validated, before any work).

    Raises:
        HandProfileError: a bad length, or a profile that cannot be read.
    """
    from dataclasses import replace

    from handbridge.errors import HandProfileError
    from handbridge.hand import anthropometry
    from handbridge.hand.profile import HandProfile, load_profile

    path = getattr(args, "hand_profile", None)
    length = getattr(args, "hand_length", None)
    if path is not None:
        prof = load_profile(path)
        if prof.side != side:  # a user's other hand: the mirror image, the same size
            prof = replace(prof, side=side)  # type: ignore[arg-type]
        return HandSize(prof.hand_length, prof.model(), False, Path(path), prof.finger_scales)
    if length is not None:
        try:
            HandProfile(hand_length=length)
        except HandProfileError as exc:
            raise HandProfileError(f"--hand-length: {exc}") from None
        return HandSize(float(length), None, False, None)
    return HandSize(anthropometry.DEFAULT_HAND_LENGTH, None, True, None)


def _model_options(p: argparse.ArgumentParser) -> None:
    side_option(p, None, help="default: right")
    p.add_argument("--coupling", type=float, default=None, help="K in dip = K pip (default 2/3)")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="hand model YAML (like handbridge/data/human_hand.yaml)",
    )


def _base_model(args: argparse.Namespace) -> Any:
    import math
    from dataclasses import replace

    from handbridge.hand.config import HandModelConfig, load_hand_config

    cfg = load_hand_config(args.config) if args.config is not None else HandModelConfig()
    if getattr(args, "hand_profile", None) is not None:
        from handbridge.hand.profile import load_profile

        prof = load_profile(args.hand_profile)
        side = args.side or prof.side
        if prof.side != side:
            prof = replace(prof, side=side)
        ks = cfg.coupling if args.coupling is None else args.coupling
        ranges = {n: (math.radians(lo), math.radians(hi))
                  for n, (lo, hi) in cfg.joint_ranges_deg.items()}  # fmt: skip
        return prof.model(coupling=ks, joint_ranges=ranges)
    changes: dict[str, Any] = {}
    if args.side is not None:
        changes["side"] = args.side
    if args.coupling is not None:
        changes["coupling"] = args.coupling
    if getattr(args, "hand_length", None) is not None:
        changes["hand_length"] = args.hand_length
    return replace(cfg, **changes).build()


def _ik(args: argparse.Namespace) -> int:
    import numpy as np

    from handbridge.arrays import load_array
    from handbridge.hand import FINGERS, JOINT_NAMES
    from handbridge.hand.keypoint_checks import check_hand_keypoints
    from handbridge.outputs import atomic_output, check_output

    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    kp = load_array(args.keypoints, "keypoints", tail=(21, 3), npz_keys=("keypoints",))
    model = _base_model(args)
    check = check_hand_keypoints(kp, f"keypoints in {str(args.keypoints)!r}", model.side)
    valid = check.usable
    fit = None
    if args.hand_length is None:
        fit = args.fit
        model = model.fit(kp[valid], fit)
    t0 = time.perf_counter()
    res = model.inverse_keypoints_batch(kp[valid], finger_plane=not args.tip_only)
    solve_s = time.perf_counter() - t0

    t = kp.shape[0]
    angles = np.full((t, 20), np.nan)
    residuals = np.full((t, 5), np.nan)
    clamped = np.zeros((t, 5), dtype=bool)
    joint_clamped = np.zeros((t, 20), dtype=bool)
    palm = np.full((t, 4, 4), np.nan)
    angles[valid], residuals[valid], clamped[valid] = res.angles, res.residuals, res.clamped
    joint_clamped[valid], palm[valid] = res.joint_clamped, res.palm_poses
    with atomic_output(out) as tmp:
        np.savez(
            tmp,
            angles=angles,
            joint_names=np.array(JOINT_NAMES),
            residuals=residuals,
            clamped=clamped,
            joint_clamped=joint_clamped,
            palm_poses=palm,
            valid=valid,
            side=np.array(model.side),
            hand_length=np.array(model.hand_length),
            link_lengths=model.link_lengths,
            base_positions=model.base_positions,
            limits=model.limits,
        )

    outside = model.violations(res.angles)
    r_mm = res.residuals * 1e3
    summary = {
        "keypoints": str(args.keypoints),
        "out": str(out),
        "frames": int(t),
        "valid_frames": int(valid.sum()),
        "side": model.side,
        "hand_length_m": round(model.hand_length, 6),
        "fit": fit,
        "coupling": [float(k) for k in model.couplings],
        "abduction": "tip" if args.tip_only else "finger_plane",
        "residual_mm": {
            f: {
                "median": round(float(np.median(r_mm[:, i])), 3),
                "p95": round(float(np.percentile(r_mm[:, i], 95)), 3),
                "max": round(float(np.max(r_mm[:, i])), 3),
            }
            for i, f in enumerate(FINGERS)
        },
        "clamped_frames": {f: int(res.clamped[:, i].sum()) for i, f in enumerate(FINGERS)},
        "range_violations": {
            name: int(n) for name, n in zip(JOINT_NAMES, res.joint_clamped.sum(0), strict=True)
        },
        "angles_outside_limits": int(outside.sum()),
        "solve_s": round(solve_s, 6),
        "handedness": check.handedness,
        "side_mismatch": check.side_mismatch,
    }

    def text() -> None:
        print(
            f"{summary['valid_frames']}/{t} frames, {model.side} hand, hand length "
            f"{model.hand_length * 1e3:.1f} mm (fit: {fit or 'none'}), "
            f"solved in {solve_s * 1e3:.1f} ms"
        )
        print(f"{'finger':<8} {'median mm':>10} {'p95 mm':>8} {'max mm':>8} {'clamped':>8}")
        for f in FINGERS:
            r = summary["residual_mm"][f]
            print(
                f"{f:<8} {r['median']:>10.2f} {r['p95']:>8.2f} {r['max']:>8.2f} "
                f"{summary['clamped_frames'][f]:>8d}"
            )
        held = {k: v for k, v in summary["range_violations"].items() if v}
        print(
            "joints held at a limit (frames): "
            + (", ".join(f"{k} {v}" for k, v in held.items()) or "none")
        )
        print(f"angles outside limits: {summary['angles_outside_limits']}; wrote {out}")
        if check.side_mismatch:
            print(f"warning: the keypoints look like a {check.handedness} hand, not {model.side}")

    print_result(args, summary, text)
    return 0


def _model(args: argparse.Namespace) -> int:
    import numpy as np

    from handbridge.hand import FINGERS, JOINT_NAMES

    model = _base_model(args)
    info = {
        "side": model.side,
        "hand_length_m": model.hand_length,
        "couplings": model.couplings.tolist(),
        "link_lengths_m": {f: model.link_lengths[i].tolist() for i, f in enumerate(FINGERS)},
        "base_positions_m": {f: model.base_positions[i].tolist() for i, f in enumerate(FINGERS)},
        "limits_deg": {
            n: np.rad2deg(model.limits[i]).round(3).tolist() for i, n in enumerate(JOINT_NAMES)
        },
    }

    def text() -> None:
        print(f"{model.side} hand, hand length {model.hand_length * 1e3:.1f} mm")
        print(f"{'finger':<8} {'links mm':>22} {'base (x, y, z) mm':>24}")
        for i, f in enumerate(FINGERS):
            links = " ".join(f"{v * 1e3:6.1f}" for v in model.link_lengths[i])
            base = " ".join(f"{v * 1e3:6.1f}" for v in model.base_positions[i])
            print(f"{f:<8} {links:>22} {base:>24}")
        for i, n in enumerate(JOINT_NAMES):
            lo, hi = np.rad2deg(model.limits[i])
            print(f"  {n:<16} [{lo:7.1f}, {hi:7.1f}] deg")

    print_result(args, info, text)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from handbridge.commands.vision import open_stereo_source
    from handbridge.errors import HandProfileError
    from handbridge.hand.profile import save_profile
    from handbridge.stereo import StereoRig
    from handbridge.vision import SkinModel
    from handbridge.vision.hand_size import calibrate_profile
    from handbridge.vision.tracker import TrackerConfig

    if args.out.suffix.lower() not in (".yaml", ".yml"):
        raise HandProfileError(
            f"--out {str(args.out)!r}: a hand profile is a YAML file; valid suffixes: "
            "'.yaml', '.yml'"
        )
    if args.out.is_dir():
        raise HandProfileError(f"--out {str(args.out)!r} is a folder, not a file")
    rig = StereoRig.load(args.calib)
    skin = SkinModel.load(args.skin) if args.skin else None
    t0 = time.perf_counter()
    with open_stereo_source(args.left, args.right, args.fps) as source:
        frames = tqdm(source, desc="calibrate", unit="frame", disable=args.json, file=sys.stderr)
        cal = calibrate_profile(frames, rig, args.side, tracker=TrackerConfig(), skin=skin)
    seconds = time.perf_counter() - t0
    from handbridge.outputs import atomic_output

    with atomic_output(args.out) as tmp:  # nothing half-written on a failure
        save_profile(cal.profile, tmp)
    p = cal.profile
    summary = {
        "out": str(args.out),
        "side": p.side,
        "hand_length_m": p.hand_length,
        "spread_m": p.spread,
        "frames_measured": p.frames,
        "frames": cal.frames,
        "frames_with_hand": cal.frames_with_hand,
        "seconds": round(seconds, 3),
    }
    text = (
        f"{p.side} hand, hand length {p.hand_length * 1e3:.1f} mm (spread "
        f"{p.spread * 1e3:.2f} mm over {p.frames} of {cal.frames} frames, hand found in "
        f"{cal.frames_with_hand}); wrote {args.out}"
    )
    print_result(args, summary, text)
    return 0
