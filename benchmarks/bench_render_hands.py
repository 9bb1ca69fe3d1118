"""Rendering two hands against one: time per stereo frame with ground truth and masks.

Cases, on the default rig (640x480), plain background, masks on:

- 1 hand: `SyntheticSource`, ``waving`` (the one-hand baseline);
- 1 hand of 2: `BimanualSource` with ``only_hand="right"`` on ``crossing``;
- 2 hands: `BimanualSource` on ``crossing`` and on ``handover`` (with its bar).

The cases run interleaved, one frame each in turn, so a shared machine slows them alike.
Prints median and p95 time per stereo frame [ms] and the ratio of medians to the
one-hand baseline. Usage: ``python benchmarks/bench_render_hands.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from handbridge.glbackend import select_gl_backend


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames per case (20)")
    args = parser.parse_args()
    select_gl_backend()
    from handbridge.render import BimanualConfig, BimanualSource, SyntheticConfig, SyntheticSource

    n = args.frames + 1
    cases = {
        "1 hand (waving)": SyntheticSource(SyntheticConfig(sequence="waving", frames=n)),
        "1 hand of 2 (crossing, only right)": BimanualSource(
            BimanualConfig(sequence="crossing", frames=n, only_hand="right")
        ),
        "2 hands (crossing)": BimanualSource(BimanualConfig(sequence="crossing", frames=n)),
        "2 hands (handover, bar)": BimanualSource(BimanualConfig(sequence="handover", frames=n)),
    }
    times: dict[str, list[float]] = {name: [] for name in cases}
    try:
        for src in cases.values():
            src.render_frame(0)  # GL context and caches
        for i in range(1, n):
            for name, src in cases.items():
                t0 = time.perf_counter()
                src.render_frame(i)
                times[name].append(time.perf_counter() - t0)
    finally:
        for src in cases.values():
            src.close()
    base = float(np.median(times["1 hand (waving)"]))
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores, {args.frames} frames")
    head = "case (stereo frame + truth + masks)"
    print(f"{head:38s} {'median ms':>10s} {'p95 ms':>8s} {'ratio':>6s}")
    for name, ts in times.items():
        ms = np.array(ts) * 1e3
        print(f"{name:38s} {np.median(ms):10.1f} {np.percentile(ms, 95):8.1f} "
              f"{np.median(ts) / base:6.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
