"""Acquisition: how soon the tracker's model fit finds a hand that holds an object.

The cold search (no previous fit) is the tracker's weakest step: it must find the pose
from generic starts, with the object hiding part of the hand. This starts each object
sequence at ``--phases`` evenly spaced times of its period (a hand entering in a
different pose each time), tracks ``--frames`` frames from each, and prints per
sequence and method: how many starts were acquired (a fit accepted) within two frames,
never, the frame of the first accepted fit (median, p95 over starts; never counts as
``--frames``), the fingertips reported as seen with their error against the render's
ground truth (median, p95, and how many were off by more than 10 mm), the time of the
cold frames, and the ratio of DTW's median error to the ICP baseline run in the same
process. Peak RSS last.

    python benchmarks/bench_acquisition.py [--phases 8] [--frames 20] [--background plain]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import resource
from typing import Any

import cv2
import numpy as np

SEQUENCES = ("rotating", "pushing", "pinch_grasp", "power_grasp", "moving_object")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--phases", type=int, default=8)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--sequences", default=",".join(SEQUENCES))
    ap.add_argument("--background", default="plain")
    args = ap.parse_args()
    if args.phases < 1 or args.frames < 3:
        raise SystemExit(f"--phases >= 1 and --frames >= 3 needed, got {args}")
    cv2.setNumThreads(1)
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.sequences import PERIOD
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.stereo import default_rig
    from handbridge.vision import HandTracker, TrackerConfig

    rig = default_rig()

    def starts(seq: str) -> list[tuple[SyntheticConfig, list[Any]]]:
        out = []
        for k in range(args.phases):
            cfg = SyntheticConfig(
                sequence=seq,
                frames=args.frames,
                with_object=True,
                background=args.background,
                start_time=PERIOD.get(seq, 4.0) * k / args.phases,
            )
            with SyntheticSource(cfg, rig=rig) as src:
                out.append((cfg, list(src)))
        return out

    def run(cfg: SyntheticConfig, frames: list[Any], method: str) -> dict[str, Any]:
        tracker = HandTracker(
            rig,
            TrackerConfig(method=method, side=cfg.side, hand_length=cfg.hand_length),  # type: ignore[arg-type]
        )
        first = args.frames
        err: list[float] = []
        cold: list[float] = []
        for i, fr in enumerate(frames):
            obs = tracker.observe(fr.without_truth())
            fitted = "model_fitted" in obs.flags
            if first == args.frames:
                cold.append(obs.timings.get("total", np.nan))
                if fitted:
                    first = i
            seen = obs.tips_seen
            if seen.any():
                d = np.linalg.norm(obs.tips[seen] - fr.truth.tips_left[seen], axis=1)
                err.extend(d.tolist())
        return {"first": first, "err": err, "cold": cold}

    warm = starts("pushing")[0]
    for method in ("icp", "dtw"):  # warm-up: compiled kernels load, first-call costs
        run(warm[0], warm[1][:3], method)
    print(
        f"object sequences, {args.phases} starts x {args.frames} frames each, "
        f"{args.background} background; error against the render's ground truth"
    )
    print(
        f"{'sequence':>22} {'method':>6} {'<=2':>5} {'never':>5} {'first':>5} {'p95':>4} "
        f"{'seen':>5} {'err50':>6} {'err95':>6} {'>10mm':>5} {'cold ms':>7} {'dtw/icp':>7}"
    )
    for seq in args.sequences.split(","):
        runs = starts(seq)
        med: dict[str, float] = {}
        for method in ("icp", "dtw"):
            res = [run(cfg, frames, method) for cfg, frames in runs]
            first = np.array([r["first"] for r in res])
            err = np.concatenate([r["err"] for r in res]) * 1e3 if res else np.zeros(0)
            cold = np.concatenate([r["cold"] for r in res]) * 1e3
            med[method] = float(np.median(err)) if len(err) else np.nan
            ratio = med["dtw"] / med["icp"] if method == "dtw" and med["icp"] > 0 else np.nan
            e50, e95 = (np.median(err), np.percentile(err, 95)) if len(err) else (np.nan,) * 2
            print(
                f"{seq + '+object':>22} {method:>6} {int((first <= 2).sum()):>5d} "
                f"{int((first >= args.frames).sum()):>5d} {np.median(first):5.1f} "
                f"{np.percentile(first, 95):4.0f} {len(err):>5d} {e50:6.2f} {e95:6.2f} "
                f"{int((err > 10.0).sum()):>5d} {np.median(cold):7.2f} {ratio:7.2f}"
            )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("units: frames (first accepted fit; <=2 and never: starts), tip errors [mm]")
    print(f"peak RSS: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
