"""``handbridge retarget --hands 2``: two hands' keypoints onto a pair of robot hands.

The keypoints are (N, 2, 21, 3) [m], each hand in its own hand frame, hand 0 the user's
LEFT hand; the wrists (N, 2, 4, 4) hand_to_left (left camera frame) place the hands in one
world (`--wrists`; default: still, side by side 0.3 m apart, palms to the cameras). The
output .npz holds per-hand arrays with the side as prefix (``left_q``, ``right_q``,
``left_joint_names``...: the two robots may differ), and arrays with a hand axis after
time where the shapes agree (``base_pose`` (N, 2, 7), ``within_penetration`` (N, 2),
``pair_backoff`` (N, 2), ``held`` (N, 2)), ``between_penetration`` (N,) and
``hand_sides`` ["left", "right"].
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from handbridge.commands.output import print_result
from handbridge.errors import ConfigError

SIDES = ("left", "right")


def _wrists(args: argparse.Namespace, n: int) -> np.ndarray:
    from handbridge.retarget.pair import facing_wrists

    if args.wrists is None:
        return facing_wrists(np.full(n, 0.3))
    from handbridge.arrays import load_array

    w = load_array(args.wrists, "wrists", tail=(2, 4, 4), npz_keys=("wrists",))
    if len(w) != n:
        raise ConfigError(
            f"--wrists {str(args.wrists)!r} has {len(w)} frames, the keypoints {n}; give one "
            "(2, 4, 4) hand_to_left pair per frame"
        )
    return w


def retarget_pair(args: argparse.Namespace) -> int:
    """Run ``retarget --hands 2`` (the options of ``handbridge retarget``)."""
    from handbridge.outputs import atomic_output, check_output

    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    if args.poses is not None:
        raise ConfigError(
            "--poses takes one hand; with --hands 2 give --keypoints (N, 2, 21, 3) [m], "
            "hand 0 the left hand"
        )
    if args.side != "right":
        raise ConfigError(
            f"--side {args.side} does not apply with --hands 2 (hand 0 is the left hand, "
            "hand 1 the right); name the robots with --robot (right) and --robot-left"
        )
    if args.config is not None or args.render is not None:
        opt = "--config" if args.config is not None else "--render"
        raise ConfigError(
            f"{opt} is for one hand; with --hands 2 name the robots with --robot (right) and "
            "--robot-left (default: the left model of --robot)"
        )
    from handbridge.arrays import load_array
    from handbridge.retarget.pair import PairRetargeter, check_pair_keypoints, pair_configs
    from handbridge.retarget.summary import stack_commands, summarize

    configs = pair_configs(args.robot, args.robot_left)
    kp = load_array(args.keypoints, "keypoints", tail=(2, 21, 3), npz_keys=("keypoints",))
    kp = check_pair_keypoints(kp, f"keypoints in {str(args.keypoints)!r}")
    wrists = _wrists(args, len(kp))
    pair = PairRetargeter(configs, args.method)
    commands = pair.retarget_sequence(kp, wrists)
    arrays: dict[str, Any] = {"hand_sides": np.array(SIDES)}
    summary: dict[str, Any] = {"hands": 2, "robots": [c.name for c in configs]}
    for h, side in enumerate(SIDES):
        cmds = [c.commands[h] for c in commands]
        r = pair.retargeters[h]
        s = summarize(cmds, r.robot.limits, configs[h].safety.penetration_tolerance, r.error_labels)
        summary[side] = {"robot": configs[h].name, "method": r.method, **s}
        for key, value in stack_commands(cmds).items():
            arrays[f"{side}_{key}"] = value
        arrays[f"{side}_joint_names"] = np.array(r.joint_names)
        arrays[f"{side}_fingers"] = np.array(r.error_labels)
    between = np.array([c.between for c in commands])
    measured = [pair.measure(c) for c in commands]  # MuJoCo's check of what was sent
    arrays["base_pose"] = np.array([[k.base_pose for k in c.commands] for c in commands])
    arrays["within_penetration"] = np.array([c.within for c in commands])
    arrays["between_penetration"] = between
    arrays["pair_backoff"] = np.array([c.pair_backoff for c in commands])
    arrays["held"] = np.array([[k.held for k in c.commands] for c in commands])
    arrays["pair_time"] = np.array([c.time for c in commands])
    tol = pair.guard.settings.penetration_tolerance
    worst = np.array([m.deepest for m in measured])
    t = arrays["pair_time"] * 1e3
    summary["pair"] = {
        "frames": len(commands),
        "limit_violations": int(
            sum(not pair.guard.within_limits([k.q for k in c.commands]) for c in commands)
        ),
        "between_max_mm": round(float(between.max() * 1e3), 4),
        "penetration_frames": int((worst > tol).sum()),
        "max_penetration_mm": round(float(worst.max() * 1e3), 4),
        "backoff_frames": int(arrays["pair_backoff"].any(axis=1).sum()),
        "time_ms": {
            "median": round(float(np.median(t)), 4),
            "p95": round(float(np.percentile(t, 95)), 4),
        },
    }
    with atomic_output(out) as tmp:
        np.savez(tmp, allow_pickle=False, **arrays)
    summary["out"] = str(out)

    def text() -> None:
        p = summary["pair"]
        print(f"{' + '.join(summary['robots'])}: {p['frames']} frames, 2 hands -> {out}")
        for side in SIDES:
            s = summary[side]
            print(
                f"  {side:5s} {s['robot']}: tip error median {s['tip_error_mm']['median']:.2f} mm, "
                f"limit violations {s['limit_violations']}, within-hand > tol frames "
                f"{s['penetration_frames']}"
            )
        print(
            f"  pair: limit violations {p['limit_violations']}, penetration > tol frames "
            f"{p['penetration_frames']} (max {p['max_penetration_mm']:.3f} mm, between "
            f"{p['between_max_mm']:.3f} mm), backed off {p['backoff_frames']} frames, time "
            f"median {p['time_ms']['median']:.2f} ms, p95 {p['time_ms']['p95']:.2f} ms"
        )

    print_result(args, summary, text)
    return 0


__all__ = ["retarget_pair"]
