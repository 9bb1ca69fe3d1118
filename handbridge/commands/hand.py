"""``handbridge hand ...``: the human hand model and its inverse kinematics."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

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
"""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``hand ik`` and ``hand model`` to the handbridge parser."""
    hand = sub.add_parser(
        "hand",
        help="human hand model and closed-form IK",
        description="The human hand model (thesis 4.1) and its closed-form inverse kinematics.",
        epilog="example: handbridge hand ik --keypoints kp.npy --out angles.npz --json",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    hsub = hand.add_subparsers(dest="hand_command", metavar="SUBCOMMAND")
    hand.set_defaults(func=lambda args: _no_subcommand(hand))

    ik = hsub.add_parser(
        "ik",
        help="joint angles for a keypoint file",
        description="Closed-form IK (thesis eq. 4.11) for every frame of a keypoint file.",
        epilog=_IK_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ik.add_argument("--keypoints", required=True, type=Path, help="(T, 21, 3) .npy file [m]")
    ik.add_argument("--out", required=True, type=Path, help="output .npz file")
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
    ik.add_argument("--json", action="store_true", help="print the summary as JSON")
    ik.set_defaults(func=_ik)

    model = hsub.add_parser(
        "model",
        help="print the hand model's geometry and ranges",
        description="Print the hand model: link lengths, finger bases, joint ranges.",
        epilog=_MODEL_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _model_options(model)
    model.add_argument("--hand-length", type=float, help="hand length [m] (default 0.18)")
    model.add_argument("--json", action="store_true", help="print as JSON")
    model.set_defaults(func=_model)


def _model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--side", choices=("right", "left"), default=None, help="default: right")
    p.add_argument("--coupling", type=float, default=None, help="K in dip = K pip (default 2/3)")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="hand model YAML (like handbridge/data/human_hand.yaml)",
    )


def _no_subcommand(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _base_model(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from handbridge.hand.config import HandModelConfig, load_hand_config

    cfg = load_hand_config(args.config) if args.config is not None else HandModelConfig()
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
    from handbridge.outputs import atomic_output, check_output, json_text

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
    if args.json:
        print(json_text(summary, indent=2))
        return 0
    print(
        f"{summary['valid_frames']}/{t} frames, {model.side} hand, hand length "
        f"{model.hand_length * 1e3:.1f} mm (fit: {fit or 'none'}), solved in {solve_s * 1e3:.1f} ms"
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
    if args.json:
        from handbridge.outputs import json_text

        print(json_text(info, indent=2))
        return 0
    print(f"{model.side} hand, hand length {model.hand_length * 1e3:.1f} mm")
    print(f"{'finger':<8} {'links mm':>22} {'base (x, y, z) mm':>24}")
    for i, f in enumerate(FINGERS):
        links = " ".join(f"{v * 1e3:6.1f}" for v in model.link_lengths[i])
        base = " ".join(f"{v * 1e3:6.1f}" for v in model.base_positions[i])
        print(f"{f:<8} {links:>22} {base:>24}")
    for i, n in enumerate(JOINT_NAMES):
        lo, hi = np.rad2deg(model.limits[i])
        print(f"  {n:<16} [{lo:7.1f}, {hi:7.1f}] deg")
    return 0
