"""handbridge batch on Ray: throughput with 2 workers against 1, outputs identical, memory.

Records (once, cached) N short synthetic captures, then runs ``batch OP`` over them on a
fresh local Ray instance with 1 worker and with 2, and prints per run: wall time (from
the first task to the last result), Ray start-up, items/s, frames/s, per-item time
(median, p95) and each worker's peak RSS after its first and its last task (flat memory:
equal); then the throughput ratio and whether the outputs are identical byte for byte.

    python benchmarks/bench_batch.py                  # 20 captures of 4 frames, replay
    python benchmarks/bench_batch.py --op track --items 10 --frames 6

On the shared 2-core development machine the ratio depends on what else runs there.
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--op", default="replay", choices=("track", "export", "replay"))
    parser.add_argument("--items", type=int, default=20)
    parser.add_argument("--frames", type=int, default=4)
    default = Path(tempfile.gettempdir()) / "hb-bench-batch"
    parser.add_argument("--captures", type=Path, default=default, help="capture cache folder")
    args = parser.parse_args()

    from handbridge.batch import BatchConfig, run_batch
    from handbridge.glbackend import select_gl_backend
    from handbridge.pipeline import use_checkout_models

    select_gl_backend()
    use_checkout_models()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    t0 = time.perf_counter()
    captures = record_captures(args.captures, args.items, args.frames)
    print(f"{len(captures)} captures of {args.frames} frames in {args.captures} "
          f"({time.perf_counter() - t0:.0f} s to record or find)")  # fmt: skip
    out_root = Path(tempfile.mkdtemp(prefix="hb-bench-batch-out-"))
    runs = {}
    for workers in (1, 2):
        out = out_root / f"w{workers}"
        report = run_batch(args.op, captures, out, BatchConfig(workers=workers))
        runs[workers] = (report, out)
    print(f"\nbatch {args.op}: {len(captures)} items; cpus {os.cpu_count()}; load average "
          f"{os.getloadavg()[0]:.1f} (shared machine)")  # fmt: skip
    print(f"{'workers':>7} {'engine':<22} {'wall s':>7} {'start s':>7} {'items/s':>7} "
          f"{'frames/s':>8} {'item med s':>10} {'item p95 s':>10} {'failed':>6}  peak RSS MiB "
          "per worker (after tasks 1, ..., last)")  # fmt: skip
    for workers, (report, _) in runs.items():
        times = sorted(r.seconds for r in report.results)
        p95 = times[min(len(times) - 1, round(0.95 * (len(times) - 1)))]
        rss: dict[int, list[float]] = {}
        for r in report.results:
            rss.setdefault(r.worker, []).append(r.peak_rss_mb)
        steps = [v[:: max(1, len(v) // 4)] + v[-1:] for v in rss.values()]
        memory = ", ".join(
            " -> ".join(f"{x:.0f}" for x in step) + f" ({len(v)} tasks)"
            for step, v in zip(steps, rss.values(), strict=True)
        )
        print(f"{workers:>7} {report.engine:<22} {report.wall:>7.1f} {report.startup:>7.1f} "
              f"{len(report.results) / report.wall:>7.3f} {report.fps:>8.2f} "
              f"{statistics.median(times):>10.2f} {p95:>10.2f} {report.count('failed'):>6}  "
              f"{memory}")  # fmt: skip
    ratio = runs[2][0].fps / runs[1][0].fps if runs[1][0].fps else float("nan")
    same = tree(runs[1][1]) == tree(runs[2][1])
    print(f"\nthroughput ratio 2 workers / 1 worker: {ratio:.2f}x (goal >= 1.6x)")
    print(f"outputs identical byte for byte: {same} ({len(tree(runs[1][1]))} files)")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
