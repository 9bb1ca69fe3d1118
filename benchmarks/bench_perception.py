"""Perception speed: one stereo pair (two 640x480 images) to a `HandObservation`.

Renders a few sequences once (the renderer is not timed), then times
`HandTracker.observe` on every frame, single-threaded (OpenCV and BLAS limited to one
thread), with the tracker's own per-stage timings, without the silhouette model fit (the
contour tracker alone). The ICP tracker runs on the same frames in the same process as
the baseline. Prints median and p95 per stage, the ratio to the baseline, the thread's
CPU time per pair (``observe (cpu)``: less sensitive than wall time to other processes
on a loaded machine), rows with the model fit on (DTW), and, with the keypoint detector
installed (``--detector auto``), the tracker with the detector fused two ways: as
scheduled (`FusionConfig`: every 4th frame, while the fit is cold, when a tip went
unreported; on a crop around the tracked hand by the lite landmark model, without the
palm detector)
and on every frame (``FusionConfig(every=1, min_seen=5, cold_every=1, hold=0)``, the
detector's full cost); for each the share of frames it ran on and its own time there.
Then peak RSS. Compiled kernels and the detector are warmed up on the first frames
before timing.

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
    ap.add_argument(
        "--detector",
        default="auto",
        choices=("auto", "mediapipe", "none"),
        help="the fused rows' detector (auto: when installed; none: no fused rows)",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.stereo import default_rig
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.detector import make_detector
    from handbridge.vision.detector.fusion import FusionConfig

    rig = default_rig()
    frames = {}
    for seq in args.sequences.split(","):
        with SyntheticSource(
            SyntheticConfig(sequence=seq, frames=args.frames, background=args.background)
        ) as src:
            frames[seq] = [f.without_truth() for f in src]

    detector = make_detector(args.detector)
    every_frame = FusionConfig(every=1, min_seen=5, cold_every=1, hold=0)

    def run(
        method: str, model_fit: bool, timed: bool = True, fusion: FusionConfig | None = None
    ) -> dict[str, list[float]]:
        stages: dict[str, list[float]] = {}
        wall: list[float] = []
        cpu: list[float] = []
        ran: list[float] = []
        for _seq, frs in frames.items():
            cfg = TrackerConfig(method=method, model_fit=model_fit)  # type: ignore[arg-type]
            fused = fusion is not None and detector is not None
            tracker = HandTracker(rig, cfg, detector=detector if fused else None, fusion=fusion)
            for fr in frs if timed else frs[:3]:
                runs = tracker.fusion.runs if tracker.fusion is not None else 0
                t0, c0 = time.perf_counter(), time.thread_time()
                obs = tracker.observe(fr)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.thread_time() - c0)
                for k, v in obs.timings.items():
                    stages.setdefault(k, []).append(v)
                if tracker.fusion is not None:
                    ran.append(float(tracker.fusion.runs > runs))
                    if tracker.fusion.runs > runs:
                        stages.setdefault("detector (ran)", []).append(obs.timings["detector"])
        stages["observe (wall)"] = wall
        stages["observe (cpu)"] = cpu
        stages["ran"] = ran
        return stages

    for method in ("icp", "dtw"):  # warm-up: compiled kernels load, first-call costs
        run(method, False, timed=False)
        run(method, True, timed=False)
    if detector is not None:
        run("dtw", True, timed=False, fusion=FusionConfig())
    results = {method: run(method, False) for method in ("icp", "dtw")}
    fitted = run("dtw", True)
    fused = (
        {}
        if detector is None
        else {
            "sched": run("dtw", True, fusion=FusionConfig()),
            "every": run("dtw", True, fusion=every_frame),
        }
    )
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
    if fused:
        base = float(np.median(fitted["observe (wall)"]))
        print(
            f"detector fused (DTW, model fit): {'mode':>10} {'med ms':>8} {'p95':>8} "
            f"{'/fit':>6} {'cpu med':>8} {'cpu p95':>8} {'ran %':>6} {'det med':>8} "
            f"{'det p95':>8}"
        )
        for mode, label in (("sched", "scheduled"), ("every", "every frame")):
            st = fused[mode]
            w = np.asarray(st["observe (wall)"]) * 1e3
            d = np.asarray(st.get("detector (ran)", [np.nan])) * 1e3
            c = np.asarray(st["observe (cpu)"]) * 1e3
            ran = 100.0 * float(np.mean(st["ran"])) if st["ran"] else np.nan
            print(
                f"{'':>31} {label:>11} {np.median(w):8.2f} {np.percentile(w, 95):8.2f} "
                f"{np.median(w) / 1e3 / base:6.2f} {np.median(c):8.2f} "
                f"{np.percentile(c, 95):8.2f} {ran:6.1f} {np.median(d):8.2f} "
                f"{np.percentile(d, 95):8.2f}"
            )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
