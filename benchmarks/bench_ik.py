"""Speed of the closed-form human hand IK (thesis eq. 4.11), batched and for one hand.

    python benchmarks/bench_ik.py [--hands 100000] [--repeats 7] [--single 3000]

Prints one table: per case the median and p95 time of a call, the throughput in hands/s,
the ratio against the baseline (a numerical IK with scipy.optimize.least_squares, one
hand at a time, run in this same process) and the worst angle error against the poses
the tips were made from. Goals (issue 2): >= 100,000 hands/s batched and <= 50 us for one
hand on a 2-core machine. Timings on a machine shared with other work are pessimistic.
`inverse` and `inverse_batch` are compiled with numba: their first calls (compile, or load
from the disk cache) are made and reported before any timing; one row times the numpy
`solve_fingers` path for comparison.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import least_squares

from handbridge.hand import TIP_INDICES, HandModel, random_rigid_transforms
from handbridge.hand.ik import finger_tips

TIPS = list(TIP_INDICES)


CPU_TIMES: dict[int, np.ndarray] = {}


def timed(fn: Callable[[], object], repeats: int) -> np.ndarray:
    """Wall seconds per call over `repeats` calls (after one warm-up call).

    The process CPU time of each call is kept too (`CPU_TIMES`, keyed by the id of the
    returned array): on a machine shared with other work, wall time includes waiting
    for a core, CPU time does not.
    """
    fn()
    out = np.empty(repeats)
    cpu = np.empty(repeats)
    for i in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
        cpu[i] = time.process_time() - c0
    CPU_TIMES[id(out)] = cpu
    return out


def scipy_inverse(model: HandModel, tips: np.ndarray, palm: np.ndarray) -> np.ndarray:
    """Baseline: per finger, least squares on (abd, flex, pip) with dip = K pip, bounded."""
    local = model._to_finger_frames(model._to_hand_frame(tips[None], palm[None])[:, :, None])
    angles = np.zeros(20)
    for f in range(5):
        lo, hi = model.limits[4 * f : 4 * f + 3].T
        k, links, target = model.couplings[f], model.link_lengths[f], local[0, f, 0]

        def resid(x: np.ndarray, k: float = k, links: np.ndarray = links,
                  target: np.ndarray = target) -> np.ndarray:  # fmt: skip
            return finger_tips(np.array([x[0], x[1], x[2], k * x[2]]), links) - target

        x0 = np.clip(np.array([0.0, 0.3, 0.5]), lo, hi)
        sol = least_squares(resid, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)
        angles[4 * f : 4 * f + 3] = sol.x
        angles[4 * f + 3] = k * sol.x[2]
    return angles


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hands", type=int, default=100_000, help="batch size")
    parser.add_argument("--repeats", type=int, default=7, help="timed batch calls per case")
    parser.add_argument("--single", type=int, default=3000, help="timed single-hand calls")
    parser.add_argument("--baseline", type=int, default=100, help="hands for the scipy baseline")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(2007)
    n = args.hands
    rows: list[tuple[str, np.ndarray, int, float]] = []  # name, seconds/call, hands/call, err

    # Baseline first: numerical least squares, one hand at a time.
    model = HandModel.default(coupling=2.0 / 3.0)
    wb = random_rigid_transforms(rng, args.baseline)
    qb = model.random_angles(rng, args.baseline)
    tb = model.forward_batch(wb, qb)[:, TIPS]
    times, errs = [], []
    for i in range(args.baseline):
        t0 = time.perf_counter()
        ang = scipy_inverse(model, tb[i], wb[i])
        times.append(time.perf_counter() - t0)
        errs.append(np.max(np.abs(ang - qb[i])))
    base = np.array(times)
    rows.append(("scipy least_squares, 1 hand (baseline)", base, 1, float(np.max(errs))))

    # The IK is compiled (numba): the first calls compile it, or load it from the disk
    # cache; that happens here, before anything is timed.
    t0 = time.perf_counter()
    model.inverse_batch(tb[:2], wb[:2])
    model.inverse(tb[0], wb[0])
    jit_warmup = time.perf_counter() - t0

    for k, label in ((1.0, "K=1 quadratic"), (0.5, "K=1/2 cubic"), (2.0 / 3.0, "K=2/3 quintic"),
                     (0.6, "K=0.6 numeric")):  # fmt: skip
        m = HandModel.default(coupling=k)
        w = random_rigid_transforms(rng, n)
        q = m.random_angles(rng, n)
        tips = m.forward_batch(w, q)[:, TIPS]
        res = m.inverse_batch(tips, w)
        err = float(np.max(np.abs(res.angles - q)))
        secs = timed(lambda m=m, t=tips, w=w: m.inverse_batch(t, w), args.repeats)
        rows.append((f"batch {n} hands, {label}", secs, n, err))

    # The same solution in numpy (`solve_fingers`), the path the compiled one replaced.
    w = random_rigid_transforms(rng, n)
    q = model.random_angles(rng, n)
    tips = model.forward_batch(w, q)[:, TIPS]

    def numpy_batch() -> np.ndarray:
        sol = model._solve_hand_frame(model._to_hand_frame(tips, w), None)
        return sol.angles.reshape(-1, 20)

    err = float(np.max(np.abs(numpy_batch() - q)))
    secs = timed(numpy_batch, args.repeats)
    rows.append((f"batch {n} hands, K=2/3 numpy solve_fingers", secs, n, err))

    kp = model.forward_batch(w, q)
    err = float(np.max(np.abs(model.inverse_keypoints_batch(kp).angles - q)))
    secs = timed(lambda: model.inverse_keypoints_batch(kp), args.repeats)
    rows.append((f"batch {n} keypoint sets (Kabsch palm + IK)", secs, n, err))

    idx = rng.integers(0, n, size=args.single)
    tips = model.forward_batch(w, q)[:, TIPS]
    single_tips = [tips[i].copy() for i in idx]
    single_w = [w[i].copy() for i in idx]
    err = max(float(np.max(np.abs(model.inverse(single_tips[j], single_w[j]).angles - q[i])))
              for j, i in enumerate(idx[:200]))  # fmt: skip
    it = iter(range(10**9))

    def one() -> None:
        j = next(it) % args.single
        model.inverse(single_tips[j], single_w[j])

    rows.append(("1 hand, model.inverse -> HandPose", timed(one, args.single), 1, err))

    def one_batch() -> None:
        j = next(it) % args.single
        model.inverse_batch(single_tips[j][None], single_w[j][None])

    rows.append(("1 hand, inverse_batch with N = 1", timed(one_batch, args.single // 3), 1, err))

    base_rate = 1.0 / float(np.median(base))
    load = os.getloadavg()[0]
    cores = len(os.sched_getaffinity(0))
    print(
        f"bench_ik: python {platform.python_version()}, numpy {np.__version__}, "
        f"{platform.machine()}, {cores} cores, load average {load:.2f}"
    )
    head = (
        f"{'case':<46} {'median':>10} {'p95':>10} {'cpu med':>10} {'hands/s':>11} "
        f"{'vs base':>8} {'max err':>8}"
    )
    print(head)
    print("-" * len(head))
    for name, secs, hands, e in rows:
        med, p95 = float(np.median(secs)), float(np.percentile(secs, 95))
        cpu = CPU_TIMES.get(id(secs))
        cpu_med = _fmt(float(np.median(cpu))) if cpu is not None else "-"
        rate = hands / med
        print(
            f"{name:<46} {_fmt(med):>10} {_fmt(p95):>10} {cpu_med:>10} {rate:>11,.0f} "
            f"{rate / base_rate:>7.0f}x {e:>8.1e}"
        )
    print(
        "median/p95: wall time per call; cpu med: process CPU time per call; hands/s and "
        "'vs base' from the wall median; max err: worst angle error [rad]"
    )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print(f"peak RSS: {peak / 1024:.0f} MiB")
    print(f"compiled IK warm-up (compile or disk-cache load, not timed): {jit_warmup:.2f} s")
    batch_rate = n / float(np.median(rows[3][1]))
    single_us = float(np.median(rows[-2][1])) * 1e6
    single_cpu_us = float(np.median(CPU_TIMES[id(rows[-2][1])])) * 1e6
    print(
        f"goals: batched K=2/3 {batch_rate:,.0f} hands/s (goal >= 100,000): "
        f"{'met' if batch_rate >= 1e5 else 'NOT met'}; one hand {single_us:.1f} us wall, "
        f"{single_cpu_us:.1f} us CPU (goal <= 50 us): {'met' if single_us <= 50 else 'NOT met'}"
        + (" (machine loaded: timings pessimistic)" if load > 1.5 else "")
    )
    return 0


def _fmt(seconds: float) -> str:
    if seconds >= 1e-1:
        return f"{seconds:.3f} s"
    if seconds >= 1e-4:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds * 1e6:.1f} us"


if __name__ == "__main__":
    sys.exit(main())
