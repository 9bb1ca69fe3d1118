"""``handbridge retarget`` and ``handbridge robots``: retarget keypoints onto a robot hand."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from handbridge.errors import ConfigError


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``retarget`` and ``robots`` to the handbridge parser."""
    p = sub.add_parser(
        "retarget",
        help="retarget human hand keypoints onto a robot hand (joint limits, no collisions)",
        description=(
            "Per-frame robot joint targets from human hand keypoints (21 x 3, metres, in the "
            "hand frame) or hand poses, inside the joint limits and without penetration "
            "deeper than 1 mm. Writes joint positions by name, fingertip errors, minimum "
            "guarded distances and timings to an .npz file and prints a summary."
        ),
        epilog=(
            "example: handbridge retarget --robot allegro --keypoints "
            "../shared/data/human_hand_keypoints_right.npy --out q.npz --json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--robot", required=True, help="robot name (see `handbridge robots`)")
    p.add_argument("--side", choices=("right", "left"), default="right")
    p.add_argument(
        "--method",
        choices=("fingertip", "joint_map", "gripper"),
        default=None,
        help="retargeter (default: the robot config's; grippers use 'gripper')",
    )
    p.add_argument("--config", type=Path, default=None, help="a retarget config YAML instead")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--keypoints", type=Path, help="(N, 21, 3) [m] keypoints, .npy")
    src.add_argument(
        "--poses",
        type=Path,
        help="hand poses .npz with 'joint_angles' (as `handbridge track` writes) or 'angles' "
        "(as `hand ik` writes), (N, 20) [rad]; NaN rows are frames without a hand",
    )
    p.add_argument("--out", type=Path, required=True, help="output .npz")
    p.add_argument("--render", type=Path, default=None, help="also render the robot to .mp4")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_retarget)

    r = sub.add_parser(
        "robots",
        help="list the robot hands handbridge can retarget onto",
        description="The robots with shipped configs: sides, joints, fingertips.",
        epilog="example: handbridge robots --json",
    )
    r.add_argument("--json", action="store_true", help="print as JSON")
    r.add_argument("--no-load", action="store_true", help="list configs only, do not load models")
    r.set_defaults(func=_robots)


def _load_keypoints(args: argparse.Namespace, side: str) -> Any:
    """(N, 21, 3) keypoints [m] and their `KeypointCheck`; frames no IK can use are NaN."""
    import numpy as np

    from handbridge.arrays import load_array
    from handbridge.hand.keypoint_checks import check_hand_keypoints

    if args.keypoints is not None:
        path: Path = args.keypoints
        kp = load_array(path, "keypoints", tail=(21, 3), npz_keys=("keypoints",))
        check = check_hand_keypoints(kp, f"keypoints in {str(path)!r}", side)
    else:
        path = args.poses
        angles = load_array(
            path,
            "poses",
            tail=(20,),
            npz_keys=("joint_angles", "angles"),
            allow_single=False,
            any_single_key=False,  # a robot's q.npz is not a human pose file
        )
        finite = angles[np.isfinite(angles)]
        if finite.size and np.abs(finite).max() > 2 * np.pi:
            raise ConfigError(
                f"poses in {str(path)!r}: joint angles reach {np.abs(finite).max():.4g}, beyond "
                "2 pi; they must be radians (degrees? multiply by pi/180)"
            )
        from handbridge.hand.model import HandModel

        model = HandModel.default(side="left" if side == "left" else "right")
        wrists = np.repeat(np.eye(4)[None], len(angles), axis=0)
        with np.errstate(invalid="ignore"):
            kp = model.forward_batch(wrists, np.where(np.isfinite(angles), angles, 0.0))
        kp[~np.all(np.isfinite(angles), axis=1)] = np.nan  # a frame without a hand
        check = check_hand_keypoints(kp, f"poses in {str(path)!r}")
    kp = kp.copy()
    kp[~check.usable] = np.nan  # held by the retargeter, flagged
    return kp, check


def _retarget(args: argparse.Namespace) -> int:
    from handbridge.outputs import atomic_output, check_output, json_text

    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    video = None
    if args.render is not None:  # the GL backend must be chosen before mujoco is imported
        video = check_output(args.render, "--render", suffixes=(".mp4",))
        from handbridge.glbackend import select_gl_backend

        select_gl_backend()
    import numpy as np

    from handbridge.retarget import build_retargeter, config_for, load_config, summarize

    config = load_config(args.config) if args.config else config_for(args.robot, args.side)
    keypoints, check = _load_keypoints(args, config.robot.side)
    retargeter = build_retargeter(config, args.method)
    commands = retargeter.retarget_sequence(keypoints)
    summary = summarize(
        commands,
        retargeter.robot.limits,
        config.safety.penetration_tolerance,
        retargeter.error_labels,
    )
    summary = {"robot": config.name, "method": retargeter.method, **summary}
    from handbridge.retarget.summary import stack_commands

    arrays = stack_commands(commands)
    arrays["joint_names"] = np.array(retargeter.joint_names)
    arrays["fingers"] = np.array(retargeter.error_labels)
    summary["handedness"] = check.handedness
    summary["side_mismatch"] = check.side_mismatch
    summary["unusable_frames"] = int((~check.usable).sum())
    with atomic_output(out) as tmp:
        np.savez(tmp, allow_pickle=False, **arrays)
        if video is not None:
            from handbridge.retarget.render import render_commands

            with atomic_output(video) as tmp_video:
                render_commands(retargeter.robot, arrays["q"], tmp_video, config.palm_body)
            summary["render"] = str(video)
    summary["out"] = str(out)
    if args.json:
        print(json_text(summary, indent=2))
    else:
        _print_summary(summary)
        if check.side_mismatch:
            print(
                f"  warning: the keypoints look like a {check.handedness} hand, the robot "
                f"is {config.robot.side}"
            )
    return 0


def _print_summary(s: dict[str, Any]) -> None:
    print(f"{s['robot']} ({s['method']}): {s['frames']} frames -> {s['out']}")
    rows = [
        ("time [ms]", s["time_ms"]),
        ("tip error [mm]", s["tip_error_mm"]),
    ]
    print(f"  {'':16s} {'median':>9s} {'p95':>9s} {'max':>9s}")
    for name, st in rows:
        print(f"  {name:16s} {st['median']:9.3f} {st['p95']:9.3f} {st['max']:9.3f}")
    per = s["tip_error_mm_per_finger_median"]
    if per:
        print(
            "  tip error median per finger [mm]: "
            + ", ".join(f"{k} {v:.1f}" for k, v in per.items())
        )
    print(
        f"  limit violations: {s['limit_violations']}   penetration > tol frames: "
        f"{s['penetration_frames']} (max {s['max_penetration_mm']:.3f} mm)   "
        f"min guarded distance: {s['min_guarded_distance_mm']:.2f} mm"
    )
    flags = ", ".join(f"{k} {v}" for k, v in s["flags"].items() if v)
    print(f"  success frames: {s['success_frames']}   flags: {flags or 'none'}")


def _robots(args: argparse.Namespace) -> int:
    from handbridge.errors import HandbridgeError
    from handbridge.retarget import UNSUPPORTED, config_for, known_robots

    out = []
    for robot, sides in known_robots().items():
        for side in sides:
            entry: dict[str, Any] = {"robot": robot, "side": side}
            try:
                cfg = config_for(robot, side)  # type: ignore[arg-type]
                entry.update(config=cfg.name, display_name=cfg.display_name, kind=cfg.kind)
                entry["fingertips"] = {f.finger: f.site for f in cfg.fingertips}
                if not args.no_load:
                    hand = cfg.build_robot()
                    entry["joints"] = list(hand.joint_names)
                    entry["actuators"] = len(hand.actuators)
            except HandbridgeError as exc:
                entry["error"] = str(exc)
            out.append(entry)
    for (robot, side), why in UNSUPPORTED.items():
        out.append({"robot": robot, "side": side, "error": why})
    if args.json:
        from handbridge.outputs import json_text

        print(json_text(out, indent=2))
        return 0
    for e in out:
        head = f"{e['robot']:10s} {e['side']:5s}"
        if "error" in e:
            print(f"{head}  unavailable: {e['error']}")
            continue
        print(f"{head}  {e['display_name']} ({e['kind']}), config {e['config']}")
        print(f"{'':17s} fingertips: " + ", ".join(f"{k}->{v}" for k, v in e["fingertips"].items()))
        if "joints" in e:
            print(f"{'':17s} {len(e['joints'])} joints: " + " ".join(e["joints"]))
    return 0
