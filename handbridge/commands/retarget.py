"""``handbridge retarget`` and ``handbridge robots``: retarget keypoints onto a robot hand."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from handbridge.commands.options import (
    CommandHelp,
    add_command,
    json_option,
    out_option,
    side_option,
)
from handbridge.commands.output import print_result
from handbridge.errors import ConfigError
from handbridge.methods import RETARGET_METHODS

RETARGET_HELP = CommandHelp(
    help="retarget human hand keypoints onto a robot hand (joint limits, no collisions)",
    description=(
        "Per-frame robot joint targets from human hand keypoints (21 x 3, metres, in the "
        "hand frame) or hand poses, inside the joint limits and without penetration "
        "deeper than 1 mm. Writes joint positions by name, fingertip errors, minimum "
        "guarded distances and timings to an .npz file and prints a summary."
    ),
    epilog=(
        "example: handbridge retarget --robot allegro --keypoints "
        "../shared/data/human_hand_keypoints_right.npy --out q.npz --json\n"
        "         handbridge retarget --hands 2 --robot shadow --robot-left allegro "
        "--keypoints two_hands.npy --out pair.npz"
    ),
)
"""What `handbridge retarget --help` says."""


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add ``retarget`` and ``robots`` to the handbridge parser."""
    p = add_command(sub, "retarget", _retarget, RETARGET_HELP)
    p.add_argument(
        "--robot",
        required=True,
        help="robot: a short or Menagerie name (see `handbridge robots`), an MJCF/URDF "
        "path (a config is derived from the model) or a config YAML",
    )
    side_option(p)
    p.add_argument(
        "--hands",
        type=int,
        default=1,
        help="1 (default) or 2: keypoints (N, 2, 21, 3), hand 0 the left hand, onto a pair "
        "of robot hands (--robot right, --robot-left left; collisions between them guarded)",
    )
    p.add_argument(
        "--robot-left",
        default=None,
        help="with --hands 2: the left hand's robot (default: the left model of --robot)",
    )
    p.add_argument(
        "--wrists",
        type=Path,
        default=None,
        help="with --hands 2: (N, 2, 4, 4) hand_to_left wrist poses [m] placing the hands "
        "(default: still, 0.3 m apart, palms to the cameras)",
    )
    p.add_argument(
        "--method",
        choices=RETARGET_METHODS,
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
    out_option(p, "output .npz")
    p.add_argument("--render", type=Path, default=None, help="also render the robot to .mp4")
    json_option(p)

    r = sub.add_parser(
        "robots",
        help="list the robot hands handbridge can retarget onto; `robots init` derives a config",
        description=(
            "Every Menagerie hand and gripper, each side, by Menagerie name and alias: its "
            "config (shipped and tuned, or derived from the model), joints, fingertips. "
            "`robots init HAND --out hand.yaml` writes the config derived from a model, "
            "commented, to edit."
        ),
        epilog=(
            "examples: handbridge robots --json; handbridge robots init leap_hand --out leap.yaml"
        ),
    )
    json_option(r, "print as JSON")
    r.add_argument("--no-load", action="store_true", help="list names only, do not load models")
    r.set_defaults(func=_robots)
    rsub = r.add_subparsers(dest="robots_command")
    init = rsub.add_parser(
        "init",
        help="derive a retarget config from a robot model and write it (commented YAML)",
        description=(
            "Derive fingers, fingertip sites, thumb, finger map, palm frame, scale, guarded "
            "collision pairs, couplings and actuators from a model and write them as a "
            "config YAML (the schema of handbridge/data/robots/*.yaml) for `retarget --robot FILE`."
        ),
        epilog=(
            "example: handbridge robots init "
            "../shared/peers/dex-urdf/leap_hand/leap_hand_right.urdf --out leap.yaml"
        ),
    )
    init.add_argument("hand", help="Menagerie name or alias, or an MJCF/URDF path")
    side_option(init)
    out_option(init, "config YAML to write")
    init.set_defaults(func=_robots_init)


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
    from handbridge.retarget.pair import check_hands

    if check_hands(args.hands) == 2:
        from handbridge.commands.retarget_pair import retarget_pair

        return retarget_pair(args)
    for opt, value in (("--robot-left", args.robot_left), ("--wrists", args.wrists)):
        if value is not None:
            raise ConfigError(f"{opt} needs --hands 2 (one hand: --robot and --side)")
    from handbridge.outputs import atomic_output, check_output

    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    video = None
    if args.render is not None:  # the GL backend must be chosen before mujoco is imported
        video = check_output(args.render, "--render", suffixes=(".mp4",))
        from handbridge.glbackend import select_gl_backend

        select_gl_backend()
    import numpy as np

    from handbridge.retarget import build_retargeter, load_config, summarize
    from handbridge.retarget.catalog import resolve_config

    config = load_config(args.config) if args.config else resolve_config(args.robot, args.side)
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
    if config.kind == "hand":
        from handbridge.retarget.pinch import pinch_report

        summary["pinch"] = pinch_report(retargeter.robot, config, keypoints, arrays["q"])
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

    def text() -> None:
        _print_summary(summary)
        if check.side_mismatch:
            print(
                f"  warning: the keypoints look like a {check.handedness} hand, the robot "
                f"is {config.robot.side}"
            )

    print_result(args, summary, text)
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
    for pair, p in s.get("pinch", {}).items():
        if not p["frames"]:
            print(f"  {pair}: no pinch frames (human tips within 20 mm)")
            continue
        print(
            f"  {pair}: {int(p['frames'])} pinch frames, median human {p['human_mm']:.1f} mm, "
            f"robot tips {p['robot_tips_mm']:.1f} mm, distal-link gap {p['robot_gap_mm']:.1f} mm"
        )


def _robots(args: argparse.Namespace) -> int:
    from handbridge.errors import HandbridgeError
    from handbridge.retarget.catalog import catalog, resolve_config

    out = []
    for c in catalog():
        entry: dict[str, Any] = {
            "robot": c.menagerie,
            "side": c.side,
            "aliases": list(c.aliases),
            "config": c.shipped or "derived",
        }
        if not args.no_load:
            try:
                cfg = resolve_config(c.menagerie, c.side)
                hand = cfg.build_robot()
                entry.update(display_name=cfg.display_name, kind=cfg.kind)
                entry["fingertips"] = {f.finger: f.site for f in cfg.fingertips}
                entry["joints"] = list(hand.joint_names)
                entry["actuators"] = len(hand.actuators)
                if hand.notes:
                    entry["notes"] = list(hand.notes)
            except HandbridgeError as exc:
                entry["error"] = str(exc)
        out.append(entry)

    def text() -> None:
        for e in out:
            alias = f" ({', '.join(e['aliases'])})" if e["aliases"] else ""
            head = f"{e['robot'] + alias:36s} {e['side']:5s}"
            if "error" in e:
                print(f"{head}  unavailable: {e['error']}")
                continue
            print(f"{head}  config: {e['config']}" + (f", {e['kind']}" if "kind" in e else ""))
            if "fingertips" in e:
                tips = ", ".join(f"{k}->{v}" for k, v in e["fingertips"].items())
                print(f"{'':43s} fingertips: {tips}; {len(e['joints'])} joints")
            for note in e.get("notes", []):
                print(f"{'':43s} note: {note}")

    print_result(args, out, text)
    return 0


def _robots_init(args: argparse.Namespace) -> int:
    from pathlib import Path as _Path

    from handbridge.outputs import check_output
    from handbridge.retarget.catalog import (
        ALIASES,
        CONFIG_SUFFIXES,
        MODEL_SUFFIXES,
    )
    from handbridge.retarget.derived_config import derived_yaml
    from handbridge.retarget.robot import RobotHand, menagerie_hands

    out = check_output(args.out, "--out", suffixes=(".yaml", ".yml"))
    hand_arg: str = args.hand
    p = _Path(hand_arg).expanduser()
    if p.suffix.lower() in CONFIG_SUFFIXES:
        raise ConfigError(f"robots init needs a robot model, got a config: {hand_arg}")
    if p.suffix.lower() in MODEL_SUFFIXES or p.is_file():
        hand = RobotHand.from_file(p, side=args.side)
        source = {"file": str(p.resolve()), "side": args.side}
        name = p.stem if args.side in p.stem else f"{p.stem}_{args.side}"
    else:
        menagerie = ALIASES.get(hand_arg, hand_arg)
        if menagerie not in menagerie_hands():
            from handbridge.errors import choices

            valid = sorted({*menagerie_hands(), *ALIASES})
            raise ConfigError(
                f"unknown robot {hand_arg!r}; known robots: {choices(valid)}, or an MJCF/URDF path"
            )
        hand = RobotHand.load(menagerie, args.side)
        source = {"menagerie": menagerie, "side": args.side}
        name = f"{menagerie}_{args.side}"
    text = derived_yaml(hand, source, name, notes=hand.notes)
    from handbridge.outputs import atomic_output

    with atomic_output(out) as tmp:
        tmp.write_text(text)
    print(f"wrote {out} ({name}); use it with: handbridge retarget --robot {out} ...")
    return 0
