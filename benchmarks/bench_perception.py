"""Perception speed: one stereo pair (two 640x480 images) to a `HandObservation`.

Renders a few sequences once (the renderer is not timed), then times
`HandTracker.observe` on every frame (OpenCV and BLAS limited to one thread), with the
tracker's own per-stage timings, without the silhouette model fit (the contour tracker
alone). The ICP tracker runs on the same frames in the same process as the baseline.
Prints median and p95 per stage, the ratio to the baseline, the process's CPU time per
pair (``observe (cpu)``, all threads: less sensitive than wall time to other processes
on a loaded machine), the contour tracker's figures per sequence, rows with the model
fit on (DTW), and, with the keypoint detector installed (``--detector auto``), the
tracker with the detector fused: as scheduled (`FusionConfig`: every 4th frame, every
12th while the contour measures every tip, while the fit is cold, when a tip went
unreported; on a crop around the tracked hand by the lite landmark model, without the
palm detector; a lost hand within a budget per frame, ``split_search``; the two views on
two threads, `MediaPipeConfig.parallel_views`), the previous default (``previous``:
``split_search`` off, ``every_contour`` = ``every``; frame by frame in turn with the
scheduled one, so that the machine's load falls on both alike), the same on one thread
(``one thread``), searching fast (``fast search``: `FusionConfig.transfer` with the
lite search model, one palm detection per search), and on every frame
(``FusionConfig(every=1, min_seen=5, cold_every=1, hold=0)``, the detector's full cost);
for each the share of frames it ran on and its own time there. Then peak RSS. Compiled
kernels and the detector are warmed up on the first frames before timing.

A sequence named ``<sequence>-large`` is seen by cameras of `LARGE_FOVY_DEG` vertical
field of view (60 by default): the hand about 1.8 times as wide in the image (its mask
9 % of the image instead of 3 % on waving).
``--breakdown`` adds where the time of the p95 frames goes, per stage (process CPU time
and wall, `stage_clock`).

    python benchmarks/bench_perception.py [--frames 30] [--sequences waving,waving-large]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import resource
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from handbridge.render.source import SyntheticConfig
    from handbridge.stereo import StereoRig


LARGE_FOVY_DEG = 36.0
"""[deg] the vertical field of view of a ``<sequence>-large`` sequence's cameras (the
default rig's is 60)."""


def sequence_setup(
    name: str, frames: int, background: str, seed: int = 0
) -> tuple[SyntheticConfig, StereoRig]:
    """The renderer's settings and the rig of a benchmark sequence (see the module
    docstring); ``seed``: the renderer's (0, the default, is the benchmark's)."""
    from handbridge.render.source import SyntheticConfig
    from handbridge.stereo import CameraIntrinsics, StereoRig, default_rig
    from handbridge.stereo.defaults import DEFAULT_BASELINE

    if not name.endswith("-large"):
        config = SyntheticConfig(sequence=name, frames=frames, background=background, seed=seed)
        return config, default_rig()
    rig = default_rig()
    cam = CameraIntrinsics.from_fovy(LARGE_FOVY_DEG, rig.left.width, rig.left.height)
    config = SyntheticConfig(
        sequence=name.removesuffix("-large"), frames=frames, background=background, seed=seed
    )
    return config, StereoRig.parallel(cam, DEFAULT_BASELINE)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sequences", default="waving,pinch_grasp,power_grasp,waving-large")
    ap.add_argument("--background", default="clutter")
    ap.add_argument(
        "--seed",
        type=int,
        default=0,
        help="the renders' seed (0: the benchmark's; tune on others)",
    )
    ap.add_argument(
        "--detector",
        default="auto",
        choices=("auto", "mediapipe", "none"),
        help="the fused rows' detector (auto: when installed; none: no fused rows)",
    )
    ap.add_argument(
        "--breakdown",
        action="store_true",
        help="also run the scheduled fused tracker (the model fit alone without a "
        "detector) once more with every stage clocked (`stage_clock`): where the CPU "
        "time of its p95 frames goes",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.source import SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.detector import make_detector
    from handbridge.vision.detector.fusion import FusionConfig
    from handbridge.vision.detector.mediapipe import MediaPipeConfig

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from stage_clock import StageClock, frame_kind, tail_table

    frames = {}
    rigs = {}
    for seq in args.sequences.split(","):
        config, rigs[seq] = sequence_setup(seq, args.frames, args.background, args.seed)
        with SyntheticSource(config, rig=rigs[seq]) as src:
            frames[seq] = [f.without_truth() for f in src]

    detector = make_detector(args.detector)
    # the same detector on one thread, and searching fast (see the module docstring)
    variants = (
        {}
        if detector is None
        else {
            "serial": make_detector(args.detector, MediaPipeConfig(parallel_views=False)),
            "fast": make_detector(args.detector, MediaPipeConfig(search_model="lite")),
        }
    )
    fast_search = FusionConfig(transfer=True)
    every_frame = FusionConfig(every=1, min_seen=5, cold_every=1, hold=0)
    # the schedule before the split search and the longer wait while the contour measures
    # every tip (the previous default)
    previous = FusionConfig(split_search=False, every_contour=FusionConfig().every)

    def run(
        method: str,
        model_fit: bool,
        timed: bool = True,
        fusion: FusionConfig | None = None,
        clock: StageClock | None = None,
        clocked: list[dict[str, list[float]]] | None = None,
        variant: str | None = None,
    ) -> dict[str, list[float]]:
        det = detector if variant is None else variants[variant]
        stages: dict[str, list[float]] = {}
        wall: list[float] = []
        cpu: list[float] = []
        ran: list[float] = []
        for seq, frs in frames.items():
            cfg = TrackerConfig(method=method, model_fit=model_fit)  # type: ignore[arg-type]
            fused = fusion is not None and det is not None
            tracker = HandTracker(rigs[seq], cfg, detector=det if fused else None, fusion=fusion)
            for fr in frs if timed else frs[:3]:
                runs = tracker.fusion.runs if tracker.fusion is not None else 0
                t0, c0 = time.perf_counter(), time.process_time()
                obs = tracker.observe(fr)
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                if clock is not None and clocked is not None:
                    clocked.append(clock.take())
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

    def interleaved(modes: dict[str, FusionConfig]) -> dict[str, dict[str, list[float]]]:
        """The fused tracker (DTW, model fit) under each config on the same frames, the
        configs in turn on each frame (the order rotating), so that a changing load on
        the machine falls on all alike."""
        keys = ("observe (wall)", "observe (cpu)", "ran", "detector (ran)")
        out: dict[str, dict[str, list[float]]] = {m: {k: [] for k in keys} for m in modes}
        names = list(modes)
        for seq, frs in frames.items():
            cfg = TrackerConfig(method="dtw", model_fit=True)
            trackers = {
                m: HandTracker(rigs[seq], cfg, detector=detector, fusion=f)
                for m, f in modes.items()
            }
            for i, fr in enumerate(frs):
                k = i % len(names)
                for m in names[k:] + names[:k]:
                    tracker, st = trackers[m], out[m]
                    assert tracker.fusion is not None
                    runs = tracker.fusion.runs
                    t0, c0 = time.perf_counter(), time.process_time()
                    obs = tracker.observe(fr)
                    st["observe (wall)"].append(time.perf_counter() - t0)
                    st["observe (cpu)"].append(time.process_time() - c0)
                    st["ran"].append(float(tracker.fusion.runs > runs))
                    if tracker.fusion.runs > runs:
                        st["detector (ran)"].append(obs.timings["detector"])
        return out

    for method in ("icp", "dtw"):  # warm-up: compiled kernels load, first-call costs
        run(method, False, timed=False)
        run(method, True, timed=False)
    if detector is not None:
        run("dtw", True, timed=False, fusion=FusionConfig())
        run("dtw", True, timed=False, fusion=FusionConfig(), variant="serial")
        run("dtw", True, timed=False, fusion=fast_search, variant="fast")
    results = {method: run(method, False) for method in ("icp", "dtw")}
    fitted = run("dtw", True)
    fused = (
        {}
        if detector is None
        else {
            **interleaved({"sched": FusionConfig(), "before": previous}),
            "serial": run("dtw", True, fusion=FusionConfig(), variant="serial"),
            "fast": run("dtw", True, fusion=fast_search, variant="fast"),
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
    print(
        f"{'per sequence':>16} {'wall med':>10} {'wall p95':>8} {'cpu med':>10} {'cpu p95':>8}"
        "  (DTW, no model fit: the contour tracker alone)"
    )
    start = 0
    for seq, frs in frames.items():
        w = np.asarray(results["dtw"]["observe (wall)"][start : start + len(frs)]) * 1e3
        c = np.asarray(results["dtw"]["observe (cpu)"][start : start + len(frs)]) * 1e3
        start += len(frs)
        print(
            f"{seq:>16} {np.median(w):10.2f} {np.percentile(w, 95):8.2f} "
            f"{np.median(c):10.2f} {np.percentile(c, 95):8.2f}"
        )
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
        for mode, label in (
            ("sched", "scheduled"),
            ("before", "previous"),
            ("serial", "one thread"),
            ("fast", "fast search"),
            ("every", "every frame"),
        ):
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
    if args.breakdown:
        clock = StageClock()
        clocked: list[dict[str, list[float]]] = []
        with clock.installed():
            run("dtw", True, fusion=FusionConfig() if detector else None, clock=clock,
                clocked=clocked)  # fmt: skip
        what = "detector fused, scheduled" if detector else "model fit, no detector"
        print(f"stage breakdown (DTW, {what}; process CPU time and wall):")
        names = [f"{seq}#{k}" for seq, frs in frames.items() for k in range(len(frs))]
        print(tail_table(clocked, [frame_kind(f) for f in clocked], names))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {rss:.0f} MiB")


if __name__ == "__main__":
    main()
