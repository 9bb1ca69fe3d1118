"""Retargeting speed and accuracy on the 621 real frames, one core, warm-started.

For the shipped right-hand configs (Allegro, Shadow, LEAP) and the 2F-85 gripper: per-frame
wall time of `Retarget.retarget` (median, p95), fingertip error after scaling (median,
p95, per finger), frames outside the joint limits, frames penetrating deeper than 1 mm,
and the flags raised. The joint-space map (``joint_map``) runs in the same process as the
baseline of the time ratio. Targets: fingertip median <= 1 ms (Allegro), <= 2 ms (Shadow).

    MENAGERIE_ROOT=../shared/menagerie python benchmarks/bench_retarget.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import resource
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
DATA = REPO.parent / "shared" / "data" / "human_hand_keypoints_right.npy"
MENAGERIE = REPO.parent / "shared" / "menagerie"


def main() -> int:
    if MENAGERIE.is_dir():
        os.environ.setdefault("MENAGERIE_ROOT", str(MENAGERIE))
    if not DATA.is_file():
        print(f"bench_retarget: needs {DATA}")
        return 0
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from handbridge.retarget import build_retargeter, config_for, summarize

    keypoints = np.load(DATA, allow_pickle=False)
    runs = [
        ("allegro", "fingertip"),
        ("allegro", "joint_map"),
        ("shadow", "fingertip"),
        ("shadow", "joint_map"),
        ("leap", "fingertip"),
        ("leap", "joint_map"),
        ("robotiq_2f85", "gripper"),
    ]
    rows = []
    baseline: dict[str, float] = {}
    for robot, method in runs:
        config = config_for(robot, "right")
        retargeter = build_retargeter(config, method)  # type: ignore[arg-type]
        retargeter.retarget_sequence(keypoints[:30])  # warm caches, then start over
        retargeter.reset()
        commands = retargeter.retarget_sequence(keypoints)
        s = summarize(commands, retargeter.robot.limits, 1e-3, retargeter.error_labels)
        rows.append((robot, method, s))
        if method == "joint_map":
            baseline[robot] = s["time_ms"]["median"]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{len(keypoints)} real frames (../shared/data), one core, warm-started, no filter")
    head = (
        f"{'robot':13s} {'method':10s} {'t med ms':>9s} {'t p95':>7s} {'vs map':>7s} "
        f"{'err med mm':>10s} {'err p95':>8s} {'lim viol':>8s} {'pen>1mm':>8s} "
        f"{'backoff':>7s} {'restart':>7s}"
    )
    print(head)
    print("-" * len(head))
    for robot, method, s in rows:
        ratio = s["time_ms"]["median"] / baseline[robot] if robot in baseline else float("nan")
        print(
            f"{robot:13s} {method:10s} {s['time_ms']['median']:9.3f} {s['time_ms']['p95']:7.2f} "
            f"{ratio:6.1f}x {s['tip_error_mm']['median']:10.2f} {s['tip_error_mm']['p95']:8.2f} "
            f"{s['limit_violations']:8d} {s['penetration_frames']:8d} "
            f"{s['flags']['backoff']:7d} {s['flags']['restarted']:7d}"
        )
    print("\nfingertip error median per finger [mm]:")
    for robot, method, s in rows:
        per = ", ".join(f"{k} {v:.1f}" for k, v in s["tip_error_mm_per_finger_median"].items())
        print(f"  {robot:13s} {method:10s} {per}")
    print(f"peak RSS: {rss:.0f} MiB   ('vs map': time / joint_map time, same process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
