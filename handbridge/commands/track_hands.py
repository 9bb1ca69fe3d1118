"""``track --hands 2``: both hands tracked (`handbridge.vision.bimanual`), written with a
hand axis after time.

``poses.npz`` of two hands holds the one-hand file's arrays, each per-hand array with a
hand axis after time (hand 0 the user's left hand): ``track_id`` (T, 2), ``has_hand``
(T, 2), ``tips_left`` (T, 2, 5, 3), ``tips_seen`` (T, 2, 5), ``tips_confidence``
(T, 2, 5), ``tips_source`` (T, 2, 5), ``wrist_pose_left`` (T, 2, 4, 4), ``palm_reliable``
(T, 2), ``palm_confidence`` (T, 2), ``joint_angles`` (T, 2, 20), ``keypoints_left``
(T, 2, 21, 3), ``ik_residuals`` (T, 2, 5); per frame ``frame_index``, ``timestamps``,
``time_perception`` (T,) (both hands); and ``hand_sides`` ``["left", "right"]``,
``joint_names``, ``keypoint_names``. Units: metres, radians, seconds.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from handbridge.commands.output import key_values, print_result
from handbridge.errors import ConfigError

PER_FRAME = ("frame_index", "timestamps", "time_perception")
"""Arrays of the two-hand file with one value per frame (no hand axis)."""
SHARED = ("joint_names", "keypoint_names")
"""Arrays of names, the same for both hands."""


def hands_argument(p: argparse.ArgumentParser) -> None:
    """``--hands N``: how many hands to track (1, the default, or 2)."""
    p.add_argument(
        "--hands",
        type=int,
        default=1,
        metavar="N",
        help="hands to track: 1 (default; --side picks it) or 2 (hand 0 the user's left)",
    )


def check_hands_args(args: argparse.Namespace) -> int:
    """``--hands`` checked against the other options (before any work); the count.

    Raises:
        ConfigError: ``--hands`` other than 1 or 2, or ``--side`` with two hands.
    """
    from handbridge.vision.bimanual import check_hands

    try:
        hands = check_hands(args.hands)
    except ConfigError:
        raise ConfigError(f"--hands {args.hands!r} not supported; valid: 1, 2") from None
    if hands == 2 and getattr(args, "side", None) is not None:
        raise ConfigError(
            f"--side {args.side} names the one hand of --hands 1; with --hands 2 hand 0 is "
            "the left hand and hand 1 the right (valid: leave --side out)"
        )
    return hands


def bimanual_arrays(
    observations: list[Any], poses: list[tuple[Any, Any]], models: tuple[Any, Any]
) -> dict[str, np.ndarray]:
    """Stack `BimanualObservation` s (and each hand's IK pose or None) into the
    two-hand ``poses.npz`` arrays (see the module docstring)."""
    from handbridge.io.pose_arrays import observations_to_arrays

    per_hand = [
        observations_to_arrays([o.hands[h] for o in observations], [p[h] for p in poses], models[h])
        for h in (0, 1)
    ]
    out: dict[str, np.ndarray] = {}
    for key, first in per_hand[0].items():
        if key in SHARED or key in PER_FRAME:
            out[key] = first
        else:
            out[key] = np.stack([first, per_hand[1][key]], axis=1)
    out["time_perception"] = np.array(
        [o.timings.get("total", np.nan) for o in observations], dtype=np.float64
    )
    out["hand_sides"] = np.array(["left", "right"])
    return out


def track_two_hands(args: argparse.Namespace) -> int:
    """``track --hands 2`` (options checked by the caller's parser)."""
    from tqdm import tqdm

    from handbridge.commands.hand import hand_size
    from handbridge.commands.vision import open_stereo_source, tracker_config, tracking_inputs
    from handbridge.hand.stage import solve_pose
    from handbridge.outputs import atomic_output, check_output
    from handbridge.vision.bimanual import BimanualConfig, BimanualTracker

    out = check_output(args.out, "--out", suffixes=(".npz",), add_suffix=".npz")
    sizes = (hand_size(args, "left"), hand_size(args, "right"))
    # one size from the options for both hands: measured for both or for neither
    detector, rig, skin = tracking_inputs(args, sizes[1], "hands'")
    cfg = BimanualConfig(tracker=tracker_config(args, sizes[1]))
    tracker = BimanualTracker(
        rig, cfg, skin=skin, models=(sizes[0].model, sizes[1].model), detector=detector
    )
    observations: list[Any] = []
    poses: list[tuple[Any, Any]] = []
    prev: list[Any] = [None, None]
    with open_stereo_source(args.left, args.right, args.fps) as source:
        for frame in tqdm(source, desc="track", unit="frame", disable=args.json, file=sys.stderr):
            obs = tracker.observe(frame.without_truth())
            pair = []
            for h in (0, 1):
                pose = solve_pose(tracker.trackers[h].model, obs.hands[h], prev[h])
                prev[h] = pose or prev[h]
                pair.append(pose)
            observations.append(obs)
            poses.append((pair[0], pair[1]))
    arrays = bimanual_arrays(observations, poses, tracker.models)
    with atomic_output(out) as tmp:
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
    n = len(observations)
    state = tracker.summary()
    summary = {
        "frames": n,
        "hands": 2,
        "hand_sides": ["left", "right"],
        "frames_with_hand": {
            s: int(arrays["has_hand"][:, h].sum()) for h, s in enumerate(("left", "right"))
        },
        "all_tips_seen": {
            s: int(arrays["tips_seen"][:, h].all(axis=1).sum())
            for h, s in enumerate(("left", "right"))
        },
        "hands_never_found": state["hands_never_seen"],
        "tracks": {
            s: sorted({int(x) for x in arrays["track_id"][:, h] if x >= 0})
            for h, s in enumerate(("left", "right"))
        },
        "frames_hands_merged": int(sum("hands_merged" in o.flags for o in observations)),
        # both hands fit one side's model best (two hands of one side?): kept, flagged
        "frames_side_conflict": int(
            sum(any("side_conflict" in h.flags for h in o.hands) for o in observations)
        ),
        "median_perception_ms": float(np.nanmedian(arrays["time_perception"]) * 1e3) if n else None,
        "hand_length_m": {
            s: m.hand_length for s, m in zip(("left", "right"), tracker.models, strict=True)
        },
        "method": args.method,
        "out": str(out),
    }
    lines = [key_values(summary, 22)]
    lines += [
        f"note: the {s} hand was never found (its arrays hold no hand)"
        for s in state["hands_never_seen"]
    ]
    print_result(args, summary, "\n".join(lines))
    return 0


__all__ = ["bimanual_arrays", "check_hands_args", "hands_argument", "track_two_hands"]
