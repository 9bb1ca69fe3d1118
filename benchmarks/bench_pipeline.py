"""End-to-end latency of the loop and its memory over thousands of frames.

Plain script: ``python benchmarks/bench_pipeline.py [--frames N] [--memory-frames M]``.

Latency is measured from the moment a frame arrives (the source hands it over) to the
moment its robot command exists (tracker + human IK + retargeter + safety), at 640x480,
over a rendered sequence; the goal is <= 15 ms p95. The simulation and sinks run after
the command and are timed separately. The baseline, run in the same process on the same
frames (played forward and back, as the chain gets them: the way back costs the two-hand
tracker more), is the tracker alone: the ratio says what the rest of the chain costs on
top.
Then the process CPU time per frame of the tracker alone and of the whole loop (the
chain, the simulation and the sinks: an upper bound of the chain's), which the other
processes of a loaded machine do not inflate as they do the wall time.

Memory: the full loop (with simulation) runs over ``--memory-frames`` frames (the
rendered frames played forward and back, so the motion stays continuous); the resident
set size is sampled every few hundred frames and must stay flat; the peak RSS is
printed. Timings on a machine shared with other work are pessimistic.

``--hands 2``: the two-hand loop (`handbridge.pipeline_bimanual`: both hands tracked,
IK, the pair of robots retargeted, each hand's safety, the pair guard) on a bimanual
render (``--sequence``, default ``wave_and_pinch``; ``--seed``), against the two-hand
tracker alone; the goal is <= 25 ms p95 (issue 18). Then what makes its slow frames
slow: the stage clock (the loop's stages and the tracker's own) of the frames at or above
the p95 latency against all frames. No memory run. ``--threads on``: the second hand
measured in a thread of its own (`BimanualLoopConfig.threads`; the same outputs).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))

from handbridge.errors import ConfigError  # noqa: E402
from handbridge.glbackend import select_gl_backend  # noqa: E402

select_gl_backend()

from handbridge.pipeline import LoopConfig, build_loop  # noqa: E402
from handbridge.render.source import SyntheticSource  # noqa: E402
from handbridge.stereo.frame import StereoFrame  # noqa: E402


def rss_mb() -> float:
    """Current resident set size [MiB] (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def ping_pong(frames: list[StereoFrame], n: int, fps: float) -> Iterator[StereoFrame]:
    """n frames: the rendered ones forward, backward, forward... with rising times."""
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
    for i in range(n):
        f = frames[order[i % len(order)]]
        yield StereoFrame(f.left, f.right, i / fps, i / fps, i)


def stats_ms(values: np.ndarray) -> tuple[float, float]:
    v = np.asarray(values) * 1e3
    return float(np.median(v)), float(np.percentile(v, 95))


def run_timed(
    pipe: Any, clocks: list[dict[str, float]] | None = None
) -> tuple[np.ndarray, list[float]]:
    """Run ``pipe`` (a one- or two-hand pipeline) to its end: (each frame's latency [s],
    process CPU time [s] per frame of the whole loop, simulation included). With
    ``clocks``, each frame's stage clock is appended to it: the loop's stages and the
    tracker's own (its ``timings``, prefixed ``track.``; a two-hand tracker's are both
    hands' sums) [s]."""
    lat: list[float] = []
    loop_cpu: list[float] = []
    c_prev = time.process_time()
    for r in pipe.run():
        c = time.process_time()
        loop_cpu.append(c - c_prev)
        c_prev = c
        lat.append(r.latency)
        if clocks is not None:
            clock = {k: v for k, v in r.timings.items() if k not in ("wait", "sinks")}
            for k, v in r.observation.timings.items():
                if k != "total":
                    clock[f"track.{k}"] = v
            clocks.append(clock)
    return np.array(lat), loop_cpu


def slow_frame_clock(
    latencies: np.ndarray, clocks: list[dict[str, float]], q: float = 95.0
) -> list[tuple[str, float, float]]:
    """What makes the slow frames slow: per stage (name, mean over the frames whose
    latency is at or above its ``q``-th percentile, mean over all frames) [s], the
    stages ordered by how much more the slow frames spend in them. A stage a frame
    lacks counts 0 there."""
    lat = np.asarray(latencies, dtype=float)
    if lat.ndim != 1 or len(lat) != len(clocks) or len(lat) == 0:
        raise ConfigError(
            f"latencies ({lat.shape}) and clocks ({len(clocks)} frames) must be one value "
            "and one clock per frame, at least one frame"
        )
    slow = lat >= np.percentile(lat, q)
    names = sorted({k for c in clocks for k in c})
    table = np.array([[c.get(k, 0.0) for k in names] for c in clocks]).reshape(len(lat), -1)
    rows = [
        (k, float(table[slow, j].mean()), float(table[:, j].mean())) for j, k in enumerate(names)
    ]
    return sorted(rows, key=lambda r: r[2] - r[1])


def print_slow_frames(latencies: np.ndarray, clocks: list[dict[str, float]], warm: int) -> None:
    """The stage clock of the frames at or above the p95 latency (after the first
    ``warm`` frames: the compile and track start) against all of them, in ms."""
    rows = slow_frame_clock(latencies[warm:], clocks[warm:])
    n = int(np.sum(latencies[warm:] >= np.percentile(latencies[warm:], 95)))
    print(f"the p95 frames ({n} after the first {warm}): mean ms per stage, against all frames")
    print(f"{'':<28} {'p95 frames':>10} {'all':>10} {'extra':>7}")
    for name, slow, mean in rows:
        if max(slow, mean) >= 5e-5:
            extra = (slow - mean) * 1e3
            print(f"{'  ' + name:<28} {slow * 1e3:>10.2f} {mean * 1e3:>10.2f} {extra:>7.2f}")


def print_latency(
    stages: list[tuple[str, float, float]],
    tracker_wall: list[float],
    latencies: np.ndarray,
    tracker_cpu: list[float],
    loop_cpu: list[float],
    warm: int,
    goal_ms: float,
) -> None:
    """Print the latency table: the tracker alone (the baseline), each stage's median and
    p95 (``stages``: name, median [s], p95 [s]), the chain's latency over all frames and
    after the first ``warm``, against the goal p95 ``goal_ms`` [ms], and process CPU time."""
    print(f"load average (1 min) {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'':<28} {'median ms':>10} {'p95 ms':>10} {'ratio':>7}")
    base_med, base_p95 = stats_ms(np.asarray(tracker_wall))
    print(f"{'tracker alone (baseline)':<28} {base_med:>10.2f} {base_p95:>10.2f} {1.0:>7.2f}")
    for stage, median, p95 in stages:
        if stage in ("wait", "sinks"):
            continue
        print(f"{'  ' + stage:<28} {median * 1e3:>10.2f} {p95 * 1e3:>10.2f}")
    lat_med, lat_p95 = stats_ms(latencies)
    print(f"{'latency (chain)':<28} {lat_med:>10.2f} {lat_p95:>10.2f} {lat_p95 / base_p95:>7.2f}")
    steady_med, steady_p95 = stats_ms(latencies[warm:])
    label = f"  after the first {warm} frames"
    print(f"{label:<28} {steady_med:>10.2f} {steady_p95:>10.2f} {steady_p95 / base_p95:>7.2f}")
    goal = "meets" if lat_p95 <= goal_ms else "MISSES"
    print(f"goal p95 <= {goal_ms:g} ms: {goal} ({lat_p95:.2f} ms)")
    # CPU time does not count the time other processes hold the cores (a loaded machine)
    cpu_med, cpu_p95 = stats_ms(np.asarray(tracker_cpu))
    print(f"process CPU time per frame   {'median ms':>10} {'p95 ms':>10}")
    print(f"{'tracker alone':<28} {cpu_med:>10.2f} {cpu_p95:>10.2f}")
    loop_med, loop_p95 = stats_ms(np.asarray(loop_cpu))
    print(f"{'whole loop (chain + sim)':<28} {loop_med:>10.2f} {loop_p95:>10.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", default="waving")
    parser.add_argument("--frames", type=int, default=90, help="rendered frames (latency)")
    parser.add_argument("--latency-frames", type=int, default=300, help="frames timed")
    parser.add_argument("--memory-frames", type=int, default=3000)
    parser.add_argument("--method", choices=("dtw", "icp"), default="dtw")
    parser.add_argument("--hands", type=int, choices=(1, 2), default=1)
    parser.add_argument("--seed", type=int, default=14, help="bimanual render seed (--hands 2)")
    parser.add_argument("--robot", default="allegro", help="robot pair (--hands 2)")
    parser.add_argument(
        "--threads",
        choices=("on", "off"),
        default="off",
        help="--hands 2: the second hand measured in a thread of its own (BimanualLoopConfig)",
    )
    args = parser.parse_args()
    if args.hands == 2:
        bimanual(args)
        return

    source = SyntheticSource(sequence=args.sequence, frames=args.frames, masks=False)
    frames = [f.without_truth() for f in source]
    fps = source.config.fps
    source.close()
    w, h = frames[0].left.shape[1], frames[0].left.shape[0]

    # Baseline: the tracker alone, same process, on the frames the chain gets.
    loop = build_loop(LoopConfig(method=args.method, simulate=False), source.rig)
    tracker_only = []
    tracker_cpu = []
    for f in ping_pong(frames, args.latency_frames, fps):
        t0, c0 = time.perf_counter(), time.process_time()
        loop.tracker.observe(f)
        tracker_only.append(time.perf_counter() - t0)
        tracker_cpu.append(time.process_time() - c0)

    # The chain frame -> command (fresh stages: the tracker starts a new track).
    loop = build_loop(LoopConfig(method=args.method), source.rig)
    pipe = loop.pipeline(ping_pong(frames, args.latency_frames, fps))
    latencies, loop_cpu = run_timed(pipe)
    report = pipe.report()
    loop.close()

    print(
        f"end-to-end latency, frame arrival -> robot command, {w}x{h}, {args.latency_frames} "
        f"frames ({len(frames)} rendered, played forward and back), method {args.method}"
    )
    stages = [(x.stage, x.median, x.p95) for x in report.stages]
    # the first second: the track starts, the robot IK leaves neutral
    print_latency(stages, tracker_only, latencies, tracker_cpu, loop_cpu, int(fps), 15.0)

    if args.memory_frames <= 0:
        print(f"peak RSS: {peak_rss_mb():.0f} MiB")
        return
    # Memory over many frames, full loop with simulation.
    loop = build_loop(LoopConfig(method=args.method), source.rig)
    pipe = loop.pipeline(ping_pong(frames, args.memory_frames, fps))
    checkpoints: list[tuple[int, float]] = []
    t0 = time.perf_counter()
    for r in pipe.run():
        if r.index % 500 == 0 or r.index == args.memory_frames - 1:
            checkpoints.append((r.index + 1, rss_mb()))
    wall = time.perf_counter() - t0
    loop.close()
    print()
    print(f"memory over {args.memory_frames} frames (full loop with simulation, {wall:.0f} s)")
    print(f"{'frames':>8} {'RSS MiB':>9}")
    for n, mb in checkpoints:
        print(f"{n:>8} {mb:>9.1f}")
    growth = checkpoints[-1][1] - checkpoints[1][1] if len(checkpoints) > 2 else float("nan")
    print(f"RSS growth after the first 500 frames: {growth:+.1f} MiB")
    print(
        f"peak RSS: {peak_rss_mb():.0f} MiB (includes the {len(frames)} rendered frames held "
        f"for the run, {len(frames) * 2 * w * h * 3 / 2**20:.0f} MiB)"
    )


def bimanual(args: argparse.Namespace) -> None:
    """The two-hand loop's latency and CPU time per frame against its tracker alone."""
    from handbridge.pipeline_bimanual import BimanualLoop, BimanualLoopConfig
    from handbridge.render.bimanual import BimanualSource

    sequence = "wave_and_pinch" if args.sequence == "waving" else args.sequence
    source = BimanualSource(sequence=sequence, frames=args.frames, seed=args.seed)
    frames = [f.without_truth() for f in source]
    fps, rig = source.config.fps, source.rig
    source.close()
    w, h = frames[0].left.shape[1], frames[0].left.shape[0]
    method = args.method
    # Baseline: the two-hand tracker alone, same process, on the frames the chain gets
    # (played forward and back: the way back costs the tracker more than the way there)
    threads = args.threads == "on"
    config = BimanualLoopConfig(robot=args.robot, method=method, threads=threads)
    loop = BimanualLoop(dataclasses.replace(config, simulate=False), rig)
    tracker_wall, tracker_cpu = [], []
    for f in ping_pong(frames, args.latency_frames, fps):
        t0, c0 = time.perf_counter(), time.process_time()
        loop.tracker.observe(f)
        tracker_wall.append(time.perf_counter() - t0)
        tracker_cpu.append(time.process_time() - c0)
    loop.close()
    # The chain frame -> pair command (fresh stages), with the pair simulation after it.
    loop = BimanualLoop(config, rig)
    pipe = loop.pipeline(ping_pong(frames, args.latency_frames, fps))
    clocks: list[dict[str, float]] = []
    latencies, loop_cpu = run_timed(pipe, clocks)
    summary = pipe.summary()
    tracked = pipe.hand_frames
    # QP restarts of stalled fingers (the retarget's slow frames), and those put off a
    # frame because the other hand restarted on it (`PairRetargeter.solve`).
    restarts = [getattr(r, "restarts", 0) for r in loop.pair.retargeters]
    deferred = [getattr(r, "deferred", 0) for r in loop.pair.retargeters]
    loop.close()
    print(
        f"two-hand end-to-end latency, frame arrival -> pair command ({args.robot} pair), "
        f"{w}x{h}, {args.latency_frames} frames ({len(frames)} rendered {sequence} seed "
        f"{args.seed}, played forward and back), method {method}, threads {args.threads}; "
        f"hands tracked L/R "
        f"{tracked[0]}/{tracked[1]}"
    )
    stages = [(k, st.median, st.p95) for k, st in summary.items() if k != "latency"]
    # the first second: the tracks start and their side tests run
    print_latency(stages, tracker_wall, latencies, tracker_cpu, loop_cpu, int(fps), 25.0)
    print_slow_frames(latencies, clocks, int(fps))
    print(
        f"retarget stall restarts L/R {restarts[0]}/{restarts[1]} in {len(latencies)} frames "
        f"(at most one hand a frame; put off a frame L/R {deferred[0]}/{deferred[1]})"
    )


if __name__ == "__main__":
    main()
