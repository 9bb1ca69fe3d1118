"""Perception speed: one stereo pair (two 640x480 images) to a `HandObservation`.

Renders a few sequences once (the renderer is not timed), then times
`HandTracker.observe` on every frame, single-threaded (OpenCV and BLAS limited to one
thread), with the tracker's own per-stage timings, without the silhouette model fit (the
contour tracker alone). The ICP tracker runs on the same frames in the same process as
the baseline. Prints median and p95 per stage, the ratio to the baseline, the thread's
CPU time per pair (``observe (cpu)``: less sensitive than wall time to other processes
on a loaded machine), a last row with the model fit on (DTW), and peak RSS. Compiled
kernels are warmed up on the first frames before timing.

    python benchmarks/bench_perception.py [--frames 30] [--sequences waving,pinch_grasp]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import resource
import time

import cv2
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sequences", default="waving,pinch_grasp,power_grasp")
    ap.add_argument("--background", default="clutter")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.stereo import default_rig
    from handbridge.vision import HandTracker, TrackerConfig

    rig = default_rig()
    frames = {}
    for seq in args.sequences.split(","):
        with SyntheticSource(
            SyntheticConfig(sequence=seq, frames=args.frames, background=args.background)
        ) as src:
            frames[seq] = [f.without_truth() for f in src]

    def run(method: str, model_fit: bool, timed: bool = True) -> dict[str, list[float]]:
        stages: dict[str, list[float]] = {}
        wall: list[float] = []
        cpu: list[float] = []
        for _seq, frs in frames.items():
            cfg = TrackerConfig(method=method, model_fit=model_fit)  # type: ignore[arg-type]
            tracker = HandTracker(rig, cfg)
            for fr in frs if timed else frs[:3]:
                t0, c0 = time.perf_counter(), time.thread_time()
                obs = tracker.observe(fr)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.thread_time() - c0)
                for k, v in obs.timings.items():
                    stages.setdefault(k, []).append(v)
        stages["observe (wall)"] = wall
        stages["observe (cpu)"] = cpu
        return stages

    for method in ("icp", "dtw"):  # warm-up: compiled kernels load, first-call costs
        run(method, False, timed=False)
        run(method, True, timed=False)
    results = {method: run(method, False) for method in ("icp", "dtw")}
    fitted = run("dtw", True)
    n = sum(len(v) for v in frames.values())
    print(
        f"{n} stereo pairs 640x480 ({args.sequences}, {args.background}), one thread, "
        f"no model fit (last rows: DTW with the model fit)"
    )
    print(
        f"{'stage':>16} {'dtw med ms':>10} {'dtw p95':>8} {'icp med ms':>10} {'icp p95':>8} "
        f"{'dtw/icp':>8}"
    )
    order = [
        "skin_blobs",
        "tracking",
        "contours_tips",
        "matching",
        "triangulation",
        "palm",
        "filter",
        "total",
        "observe (wall)",
        "observe (cpu)",
    ]
    for k in order:
        d = results["dtw"].get(k)
        i = results["icp"].get(k)
        if not d or not i:
            continue
        dm, dp = np.median(d) * 1e3, np.percentile(d, 95) * 1e3
        im, ip = np.median(i) * 1e3, np.percentile(i, 95) * 1e3
        print(f"{k:>16} {dm:10.2f} {dp:8.2f} {im:10.2f} {ip:8.2f} {dm / max(im, 1e-9):8.2f}")
    for k, label in (("model_fit", "fit: model_fit"), ("observe (wall)", "fit: wall"),
                     ("observe (cpu)", "fit: cpu")):  # fmt: skip
        v = np.asarray(fitted.get(k, [np.nan])) * 1e3
        print(f"{label:>16} {np.median(v):10.2f} {np.percentile(v, 95):8.2f}")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
