"""Every robot by the name a user gives it, on the 621 real frames, one core, warm-started.

For each Menagerie hand by its Menagerie name (right; left where it compiles), the 2F-85,
and the dex-urdf Allegro / Shadow / LEAP URDFs of ../shared/peers by path (their configs
derived from the model, `handbridge.retarget.catalog.resolve_config`; left robots take
the frames mirrored, x -> -x, as a left hand's): per-frame time
(median, p95), fingertip error (median, p95), frames outside the joint limits, frames
whose output penetrates deeper than 1 mm (MuJoCo's collision detection on the output,
`summarize`), and the human and robot thumb-index distances on the frames where the
human tips are within 2 cm (robot: tip sites; gap: MuJoCo geom distance between the
thumb's and the index's distal links). Targets: median <= 1 ms (<= 2 ms over 20 joints).

Then pinch preservation on the shipped Allegro, Shadow and LEAP, with it off (as before)
and on, in the same process: the gap between the thumb's and the finger's distal links
(MuJoCo geom distance) on exact synthetic approaches from the open hand to thumb-index
and thumb-middle pinches made with the human model (`pinch_poses`; median over the
frames with the human tips within 2 cm), the deepest penetration, and the fingertip error
and time on the real frames that are not pinch frames (no human thumb-finger pair within
3 cm).

    MENAGERIE_ROOT=../shared/menagerie python benchmarks/bench_robots.py [FRAMES]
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
SHARED = REPO.parent / "shared"
DATA = SHARED / "data" / "human_hand_keypoints_right.npy"
MENAGERIE = SHARED / "menagerie"
URDFS = SHARED / "peers" / "dex-urdf"
ROBOTS: list[tuple[str, str]] = [
    ("wonik_allegro", "right"),
    ("wonik_allegro", "left"),
    ("shadow_hand", "right"),
    ("shadow_hand", "left"),
    ("leap_hand", "right"),
    ("leap_hand", "left"),
    ("shadow_dexee", "right"),
    ("tetheria_aero_hand_open", "right"),
    ("tetheria_aero_hand_open", "left"),
    ("robotiq_2f85", "right"),
    (str(URDFS / "allegro_hand" / "allegro_hand_right.urdf"), "right"),
    (str(URDFS / "shadow_hand" / "shadow_hand_right.urdf"), "right"),
    (str(URDFS / "leap_hand" / "leap_hand_right.urdf"), "right"),
]
PINCH = 0.02
"""[m] human thumb-index tip distance below which a frame is a pinch frame."""


def main() -> int:
    if MENAGERIE.is_dir():
        os.environ.setdefault("MENAGERIE_ROOT", str(MENAGERIE))
    if not DATA.is_file():
        print(f"bench_robots: needs {DATA}")
        return 0
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from handbridge.errors import HandbridgeError
    from handbridge.retarget import build_retargeter, summarize
    from handbridge.retarget.catalog import resolve_config
    from handbridge.retarget.pinch import finger_gaps

    keypoints = np.load(DATA, allow_pickle=False)
    if len(sys.argv) > 1:
        keypoints = keypoints[: int(sys.argv[1])]
    human_ti = np.linalg.norm(keypoints[:, 4] - keypoints[:, 8], axis=1)
    pinch = human_ti < PINCH
    print(
        f"{len(keypoints)} real frames (../shared/data), one core, warm-started, no filter; "
        f"{int(pinch.sum())} pinch frames (human thumb-index < {PINCH * 1000:.0f} mm, "
        f"median {np.median(human_ti[pinch]) * 1000 if pinch.any() else float('nan'):.1f} mm)"
    )
    head = (
        f"{'robot':44s} {'side':5s} {'cfg':7s} {'jnt':>3s} {'t med ms':>8s} {'t p95':>6s} "
        f"{'err med':>7s} {'err p95':>7s} {'lim':>3s} {'pen>1mm':>7s} {'pinch tip mm':>12s} "
        f"{'pinch gap':>9s}"
    )
    print(head)
    print("-" * len(head))
    for robot, side in ROBOTS:
        label = robot if len(robot) < 44 else "..." + robot[-41:]
        try:
            config = resolve_config(robot, side)  # type: ignore[arg-type]
            retargeter = build_retargeter(config)
        except HandbridgeError as exc:
            print(f"{label:44s} {side:5s} unavailable: {exc}")
            continue
        # A left robot takes the left hand: the mirror of the right one (x -> -x).
        frames = keypoints * np.array([-1.0, 1.0, 1.0]) if side == "left" else keypoints
        retargeter.retarget_sequence(frames[:30])
        retargeter.reset()
        commands = retargeter.retarget_sequence(frames)
        s = summarize(commands, retargeter.robot.limits, 1e-3, retargeter.error_labels)
        cfg = "derived" if not config.path else "shipped"
        tip = gap = float("nan")
        if config.kind == "hand" and pinch.any():
            q = np.array([c.q for c in commands])[pinch]
            i_t, i_i = config.fingers.index("thumb"), config.fingers.index("index")
            sites = retargeter.robot.site_positions
            tips = [sites(qq, [config.tip_sites[i_t], config.tip_sites[i_i]]) for qq in q]
            tip = float(np.median([np.linalg.norm(a - b) for a, b in tips])) * 1000
            gap = float(np.median(finger_gaps(retargeter.robot, config, q, "index"))) * 1000
        print(
            f"{label:44s} {side:5s} {cfg:7s} {retargeter.robot.n_joints:3d} "
            f"{s['time_ms']['median']:8.3f} {s['time_ms']['p95']:6.2f} "
            f"{s['tip_error_mm']['median']:7.2f} {s['tip_error_mm']['p95']:7.2f} "
            f"{s['limit_violations']:3d} {s['penetration_frames']:7d} {tip:12.1f} {gap:9.1f}"
        )
    pinch_table(keypoints)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {rss:.0f} MiB; err: fingertip error [mm] (the gripper: opening error)")
    return 0


def pinch_table(keypoints: np.ndarray) -> None:
    """Pinch preservation off and on (see the module docstring)."""
    from handbridge.hand.joints import TIP_INDICES
    from handbridge.retarget import build_retargeter, config_for
    from handbridge.retarget.pinch import finger_gaps
    from handbridge.retarget.pinch_poses import pinch_approach
    from handbridge.retarget.settings import PinchSettings

    tips = keypoints[:, list(TIP_INDICES[1:])]
    human = np.linalg.norm(tips - keypoints[:, 4:5], axis=2)  # (N, 4) thumb to each finger
    other = ~np.any(human < 0.03, axis=1)
    approaches = {f: pinch_approach(f) for f in ("index", "middle")}
    print(
        f"\npinch preservation, off (before) / on, same process; real frames without a pinch "
        f"(no thumb-finger pair within 30 mm): {int(other.sum())}"
    )
    head = (
        f"{'robot':8s} {'pinch':5s} {'gap idx mm':>10s} {'gap mid mm':>10s} {'pen mm':>6s} "
        f"{'err med':>7s} {'err p95':>7s} {'err ratio':>9s} {'t med ms':>8s} {'t p95':>6s}"
    )
    print(head)
    print("-" * len(head))
    for robot in ("allegro", "shadow", "leap"):
        base_err = float("nan")
        for enabled in (False, True):
            config = config_for(robot).replace(pinch=PinchSettings(enabled=enabled))
            retargeter = build_retargeter(config)
            retargeter.retarget_sequence(keypoints[:30])
            retargeter.reset()
            commands = retargeter.retarget_sequence(keypoints)
            err = np.array([c.tip_errors for c in commands])[other] * 1000
            times = np.array([c.time for c in commands]) * 1000
            gaps, pen = [], 0.0
            for finger, kp in approaches.items():
                retargeter.reset()
                cmds = retargeter.retarget_sequence(kp)
                q = np.array([c.q for c in cmds])
                tip = TIP_INDICES[("thumb", "index", "middle").index(finger)]
                sel = np.linalg.norm(kp[:, 4] - kp[:, tip], axis=1) < 0.02
                gaps.append(float(np.median(finger_gaps(retargeter.robot, config, q[sel], finger))))
                pen = max(pen, max(c.penetration for c in cmds))
            med = float(np.median(err))
            if not enabled:
                base_err = med
            print(
                f"{robot:8s} {'on' if enabled else 'off':5s} {gaps[0] * 1000:10.1f} "
                f"{gaps[1] * 1000:10.1f} {pen * 1000:6.2f} {med:7.2f} "
                f"{float(np.percentile(err, 95)):7.2f} {med / base_err:8.2f}x "
                f"{float(np.median(times)):8.3f} {float(np.percentile(times, 95)):6.2f}"
            )


if __name__ == "__main__":
    sys.exit(main())
