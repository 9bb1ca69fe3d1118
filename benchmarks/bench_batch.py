"""handbridge batch on Ray: throughput with 2 workers against 1, outputs identical, memory.

Records (once, cached) N short synthetic captures, then runs ``batch OP`` over them on a
fresh local Ray instance with 1 worker and with 2, ``--repeat`` times, alternating the
order (1, 2, then 2, 1, ...) so that a change in the machine's load falls on both. Per
run: the load average, wall time (from the first item handed out to the last result),
start-up (Ray, and the workers' warm-up within it), shut-down (after the last result),
items/s, frames/s, per-item time (median, p95; CPU time per item, median) and each
worker's peak RSS after its first and its last task (flat memory: equal). Then per
repetition the throughput ratio (wall time; and end to end, start-up and shut-down
included), where one worker's time goes (in our items vs between them: Ray's hand-over
and the driver), and whether the outputs are identical byte for byte to a sequential run.

    python benchmarks/bench_batch.py                  # 20 captures of 30 frames, replay
    python benchmarks/bench_batch.py --frames 4       # tiny items: the per-item overhead
    python benchmarks/bench_batch.py --op track --items 10 --frames 6 --repeat 2

Items are 30 frames by default (2 s of video at 15 fps; real captures are hundreds of
frames): with 4-frame items (~0.1 s each) the fixed cost of an item (opening its capture,
building its stages, Ray's hand-over) is a large share of the work, which is worth seeing
with ``--frames 4`` but is not what a batch of real captures spends its time on.

On the shared 2-core development machine the ratio depends on what else runs there
(with L other busy processes and equal shares, one worker gets 2 / (L + 1) of the cores
and two get 4 / (L + 2)); Ray runs its workers at nice 15, below everything else there.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SEQUENCES = ("waving", "pinch_grasp", "rotating", "pushing", "power_grasp")


def record_captures(folder: Path, items: int, frames: int) -> list[Path]:
    """N captures of ``frames`` frames each (cached in ``folder``)."""
    from handbridge.cli import main

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(items):
        seq = SEQUENCES[k % len(SEQUENCES)]
        path = folder / f"{k:02d}_{seq}_{frames}f.mcap"
        if not path.exists():
            args = ["record", "--synthetic", seq, "--frames", str(frames)]
            code = main([*args, "--out", str(path), "--quiet", "--no-sim"])
            if code != 0:
                raise SystemExit(f"recording {path} failed")
        paths.append(path)
    return paths


def tree(root: Path) -> dict[str, bytes]:
    files = sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p.relative_to(root)): p.read_bytes() for p in files}


def sequential_reference(op: str, captures: list[Path], out: Path) -> dict[str, bytes]:
    """The outputs of the items run one after the other in this process, each on a loop
    built anew from its capture (no worker, no loop cache): what every batch must equal."""
    from handbridge.batch import run_item

    out.mkdir(parents=True, exist_ok=True)
    for capture in captures:
        result = run_item(op, str(capture), str(out))
        if result.status != "done":
            raise SystemExit(f"sequential reference: {capture} failed: {result.error}")
    return tree(out)


def loadavg() -> float:
    return os.getloadavg()[0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--op", default="replay", choices=("track", "export", "replay"))
    parser.add_argument("--items", type=int, default=20)
    parser.add_argument("--frames", type=int, default=30, help="frames per capture")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of (1, 2) workers")
    parser.add_argument(
        "--worker-nice",
        type=int,
        default=None,
        help="niceness of Ray's workers (a diagnostic; default Ray's own, 15)",
    )
    default = Path(tempfile.gettempdir()) / "hb-bench-batch"
    parser.add_argument("--captures", type=Path, default=default, help="capture cache folder")
    args = parser.parse_args()

    from handbridge.batch import BatchConfig, run_batch
    from handbridge.glbackend import select_gl_backend
    from handbridge.pipeline import use_checkout_models

    select_gl_backend()
    use_checkout_models()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    if args.worker_nice is not None:  # read by the raylet each local instance starts
        os.environ["RAY_worker_niceness"] = str(args.worker_nice)  # noqa: SIM112 (Ray's name)
    t0 = time.perf_counter()
    captures = record_captures(args.captures, args.items, args.frames)
    took = time.perf_counter() - t0
    print(f"{len(captures)} captures of {args.frames} frames in {args.captures} "
          f"({took:.0f} s to record or find); cpus {os.cpu_count()}; Ray workers at nice "
          f"{15 if args.worker_nice is None else args.worker_nice}")  # fmt: skip
    out_root = Path(tempfile.mkdtemp(prefix="hb-bench-batch-out-"))
    print(f"\nbatch {args.op}, {len(captures)} items (load: 1-minute load average before "
          "and after the run, shared machine)")  # fmt: skip
    print(f"{'rep':>3} {'workers':>7} {'load':>10} {'wall s':>7} {'start s':>7} {'warm s':>6} "
          f"{'stop s':>6} {'items/s':>7} {'frames/s':>8} {'item med s':>10} {'item p95 s':>10} "
          f"{'CPU med s':>9} {'failed':>6}  "
          "peak RSS MiB per worker (after tasks 1, ..., last)")  # fmt: skip
    runs: list[dict[int, tuple]] = []
    for rep in range(args.repeat):
        runs.append({})
        for workers in (1, 2) if rep % 2 == 0 else (2, 1):
            out = out_root / f"r{rep}w{workers}"
            before = loadavg()
            report = run_batch(args.op, captures, out, BatchConfig(workers=workers))
            load = (before, loadavg())
            runs[rep][workers] = (report, out, load)
            times = sorted(r.seconds for r in report.results)
            p95 = times[min(len(times) - 1, round(0.95 * (len(times) - 1)))]
            cpu = statistics.median(r.cpu_seconds for r in report.results)
            rss: dict[int, list[float]] = {}
            for r in report.results:
                rss.setdefault(r.worker, []).append(r.peak_rss_mb)
            steps = [v[:: max(1, len(v) // 4)] + v[-1:] for v in rss.values()]
            memory = ", ".join(
                " -> ".join(f"{x:.0f}" for x in step) + f" ({len(v)} tasks)"
                for step, v in zip(steps, rss.values(), strict=True)
            )
            print(f"{rep:>3} {workers:>7} {load[0]:>4.1f}->{load[1]:<4.1f} {report.wall:>7.1f} "
                  f"{report.startup:>7.1f} {report.warm_up:>6.1f} {report.teardown:>6.1f} "
                  f"{len(report.results) / report.wall:>7.3f} {report.fps:>8.2f} "
                  f"{statistics.median(times):>10.2f} {p95:>10.2f} {cpu:>9.3f} "
                  f"{report.count('failed'):>6}  "
                  f"{memory}", flush=True)  # fmt: skip
    print(f"\n{'rep':>3} {'ratio (wall)':>12} {'end to end':>10} {'1 worker: wall s':>16} "
          f"{'in items s':>10} {'between s':>9} {'Ray start s':>11} {'warm-up s':>9}  "
          "identical")  # fmt: skip
    ratios, same_all = [], True
    reference = sequential_reference(args.op, captures, out_root / "sequential")
    for rep, pair in enumerate(runs):
        (one, out1, _), (two, out2, _) = pair[1], pair[2]
        ratio = two.fps / one.fps if one.fps else float("nan")
        e2e = (one.wall + one.startup + one.teardown) / (two.wall + two.startup + two.teardown)
        busy = sum(r.seconds for r in one.results)
        same = tree(out1) == reference and tree(out2) == reference
        same_all &= same
        ratios.append(ratio)
        print(f"{rep:>3} {ratio:>11.2f}x {e2e:>9.2f}x {one.wall:>16.1f} "
              f"{busy:>10.1f} {one.wall - busy:>9.1f} {one.startup - one.warm_up:>11.1f} "
              f"{one.warm_up:>9.1f}  {same}")  # fmt: skip
    print(f"\nthroughput ratio 2 workers / 1 worker (wall, start-up and shut-down apart): median "
          f"{statistics.median(ratios):.2f}x over {len(ratios)} repetitions, min "
          f"{min(ratios):.2f}x, max {max(ratios):.2f}x (goal >= 1.6x)")  # fmt: skip
    print(f"outputs identical byte for byte to a sequential run (each item in this process, "
          f"its loop built anew) in every run: {same_all} ({len(reference)} files)")  # fmt: skip
    return 0 if same_all else 1


if __name__ == "__main__":
    raise SystemExit(main())
