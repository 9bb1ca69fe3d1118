"""Unknown hand size: tracking without the hand length, and ``hand calibrate``'s error.

Renders hands of 0.15, 0.18 and 0.22 m, right and left, with our renderer on clutter
backgrounds with pixel noise, seeds from 500 (clutter layout and noise that neither the
tests nor the estimator's design used: it was designed on waving and on seeds 301-324 of
rotating, pushing, pinch and power grasp; moving_object was not looked at), and tracks
each sequence three ways on the same frames, in one process: told the true length (the
baseline), not told it (the online estimate, `TrackerConfig.estimate_size`, starting
from 0.18 m), and told the default 0.18 m with no estimate (today's ``track`` without
``--hand-length``). Prints the median tip error of the seen tips of each [mm], the
ratio estimate / true length (goal <= 1.3), the estimate it ended with, and the
observe time with and without the estimate (median, p95, mean over all tracked frames;
wall and process CPU; timings on a shared machine are noisy, compare within one run
only). Then
`calibrate_profile` (``handbridge hand calibrate``) on a 2-second open-hand clip (60
frames at 30 fps, waving) per size and side: the recovered length and its error (goal
within 3 %).

Each row's seed is fixed by the row (its sequence, side and size; see `row_seed`), so a
run over a subset of sequences renders the same frames for a row as the full run does.

    PYTHONPATH=. python benchmarks/bench_hand_size.py [--frames 30] [--sequences ...]
        [--sides left] [--sizes 0.22]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from typing import Any

import cv2
import numpy as np

SIZES = (0.15, 0.18, 0.22)
SIDES = ("right", "left")
TRACKED = ("rotating", "pushing", "pinch_grasp", "power_grasp", "moving_object")
"""The sequences tracked by default, in the order their rows' seeds are laid out."""
ROWS_PER_BLOCK = len(SIDES) * len(SIZES)
"""Seeds one sequence's rows take (one per side and size); calibration takes one block."""


def _block(sequence: str | None) -> int:
    """Which block of seeds a sequence's rows take; None is the calibration clips."""
    from handbridge.errors import ConfigError
    from handbridge.render.sequences import SEQUENCES

    if sequence is None:
        return len(TRACKED)
    if sequence in TRACKED:
        return TRACKED.index(sequence)
    if sequence not in SEQUENCES:
        raise ConfigError(f"unknown sequence {sequence!r}; valid: {', '.join(SEQUENCES)}")
    others = [s for s in SEQUENCES if s not in TRACKED]
    return len(TRACKED) + 1 + others.index(sequence)


def row_seed(base: int, sequence: str | None, side: str, length: float) -> int:
    """The seed of one row, whatever else the run lists: `base` + 1 + its place among all
    rows (the default sequences in `TRACKED` order, then the calibration clips, sequence
    None, then any other sequence), each block sides then sizes. The default run keeps
    the seeds it always had (base + 1 .. base + 36)."""
    from handbridge.errors import ConfigError

    if side not in SIDES or length not in SIZES:
        raise ConfigError(f"row side {side!r}, length {length!r}; valid: {SIDES} x {SIZES}")
    within = SIDES.index(side) * len(SIZES) + SIZES.index(length)
    return base + 1 + _block(sequence) * ROWS_PER_BLOCK + within


def row_filter(sides: str, sizes: str) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """The sides and hand lengths [m] of ``--sides`` and ``--sizes`` (comma-separated), in the
    benchmark's order; a row keeps its seed (`row_seed`) whichever are listed."""
    from handbridge.errors import ConfigError

    want_sides = {s.strip() for s in sides.split(",") if s.strip()}
    try:
        want_sizes = {float(s) for s in sizes.split(",") if s.strip()}
    except ValueError as exc:
        raise ConfigError(f"--sizes {sizes!r}: comma-separated lengths from {SIZES}") from exc
    bad = sorted(want_sides - set(SIDES)) + sorted(str(x) for x in want_sizes - set(SIZES))
    if bad or not want_sides or not want_sizes:
        raise ConfigError(
            f"rows --sides {sides!r} --sizes {sizes!r} ({', '.join(bad) or 'none listed'}); "
            f"valid: sides {SIDES}, sizes {SIZES}"
        )
    return tuple(s for s in SIDES if s in want_sides), tuple(x for x in SIZES if x in want_sizes)


def _render(cfg: Any, rig: Any) -> list[Any]:
    from handbridge.render.source import SyntheticSource

    with SyntheticSource(cfg, rig=rig) as src:
        return list(src)


def _track(
    frames: list[Any], rig: Any, cfg: Any
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Seen-tip errors (N,) [m], the final model length [m], observe times (T,) [s], wall
    and process CPU."""
    from handbridge.vision import HandTracker

    tracker = HandTracker(rig, cfg)
    errs: list[np.ndarray] = []
    times: list[float] = []
    cpu: list[float] = []
    for fr in frames:
        t0, c0 = time.perf_counter(), time.process_time()
        obs = tracker.observe(fr.without_truth())
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        if not obs.has_hand or not obs.tips_seen.any():
            continue
        seen = obs.tips_seen
        errs.append(np.linalg.norm(obs.tips[seen] - fr.truth.tips_left[seen], axis=1))
    e = np.concatenate(errs) if errs else np.full(1, np.nan)
    return e, tracker.model.hand_length, np.asarray(times), np.asarray(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=30, help="frames per tracked sequence")
    ap.add_argument("--sequences", default=",".join(TRACKED))
    ap.add_argument("--sides", default=",".join(SIDES), help="tracked rows' sides")
    ap.add_argument(
        "--sizes", default=",".join(str(x) for x in SIZES), help="tracked rows' lengths [m]"
    )
    ap.add_argument("--seed", type=int, default=500)
    ap.add_argument("--no-calibrate", action="store_true")
    args = ap.parse_args()
    sides, sizes = row_filter(args.sides, args.sizes)
    cv2.setNumThreads(1)
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.render.effects import SensorEffects
    from handbridge.render.source import SyntheticConfig
    from handbridge.stereo import default_rig
    from handbridge.vision import TrackerConfig
    from handbridge.vision.hand_size import calibrate_profile

    rig = default_rig()
    noise = SensorEffects(noise_sigma=2.0)
    print(
        f"tracking: {args.frames} frames per sequence, clutter, noise 2; median seen-tip "
        "error [mm]; estimate starts at 0.18 m"
    )
    print(
        f"{'sequence':<12} {'side':<5} {'L m':>5} {'true':>6} {'estim':>6} {'ratio':>6} "
        f"{'0.18':>6} {'est. L m':>8}"
    )
    # warm-up: the compiled kernels load on first use (not timed, not scored)
    warm = _render(SyntheticConfig(sequence="waving", frames=3, seed=args.seed), rig)
    _track(warm, rig, TrackerConfig())
    _track(warm, rig, TrackerConfig(estimate_size=True))
    ratios = []
    t_true: list[np.ndarray] = []
    t_est: list[np.ndarray] = []
    c_true: list[np.ndarray] = []
    c_est: list[np.ndarray] = []
    for seq in args.sequences.split(","):
        for side in sides:
            for length in sizes:
                seed = row_seed(args.seed, seq, side, length)
                cfg = SyntheticConfig(
                    sequence=seq, frames=args.frames, side=side, hand_length=length,  # type: ignore[arg-type]
                    background="clutter", effects=noise, seed=seed,
                )  # fmt: skip
                frames = _render(cfg, rig)
                true_cfg = TrackerConfig(side=side, hand_length=length)  # type: ignore[arg-type]
                true_e, _, tt, ct = _track(frames, rig, true_cfg)
                est_e, est_l, te, ce = _track(
                    frames,
                    rig,
                    TrackerConfig(side=side, estimate_size=True),  # type: ignore[arg-type]
                )
                def_e, _, _, _ = _track(frames, rig, TrackerConfig(side=side))  # type: ignore[arg-type]
                t, e, d = (float(np.nanmedian(x)) * 1e3 for x in (true_e, est_e, def_e))
                ratios.append(e / t)
                t_true.append(tt)
                t_est.append(te)
                c_true.append(ct)
                c_est.append(ce)
                print(
                    f"{seq:<12} {side:<5} {length:5.2f} {t:6.2f} {e:6.2f} {e / t:6.2f} "
                    f"{d:6.2f} {est_l:8.4f}"
                )
    r = np.asarray(ratios)
    for label, ts in (
        ("true length", t_true),
        ("estimated", t_est),
        ("true, CPU", c_true),
        ("estim., CPU", c_est),
    ):
        v = np.concatenate(ts) * 1e3
        print(
            f"observe ms, {label:<11}: median {np.median(v):6.2f}  p95 "
            f"{np.percentile(v, 95):6.2f}  mean {np.mean(v):6.2f} (same frames, same process)"
        )
    print(
        f"ratio estimate / true length: median {np.median(r):.2f}, max {r.max():.2f} "
        f"(goal <= 1.3 on every row: {'met' if r.max() <= 1.3 else 'NOT met'})"
    )
    if args.no_calibrate:
        return
    print("\ncalibration: 60 frames (2 s at 30 fps), waving, clutter, noise 2")
    print(
        f"{'side':<5} {'L m':>5} {'measured':>9} {'error %':>8} {'spread mm':>9} "
        f"{'frames':>6} {'s':>6}"
    )
    worst = 0.0
    for side in SIDES:
        for length in SIZES:
            seed = row_seed(args.seed, None, side, length)
            cfg = SyntheticConfig(
                sequence="waving", frames=60, fps=30.0, side=side, hand_length=length,  # type: ignore[arg-type]
                background="clutter", effects=noise, seed=seed,
            )  # fmt: skip
            frames = _render(cfg, rig)
            t0 = time.perf_counter()
            cal = calibrate_profile(frames, rig, side)  # type: ignore[arg-type]
            dt = time.perf_counter() - t0
            p = cal.profile
            err = (p.hand_length / length - 1.0) * 100.0
            worst = max(worst, abs(err))
            print(
                f"{side:<5} {length:5.2f} {p.hand_length:9.4f} {err:8.2f} {p.spread * 1e3:9.2f} "
                f"{p.frames:6d} {dt:6.1f}"
            )
    print(f"worst calibration error {worst:.2f} % (goal 3 %: {'met' if worst <= 3 else 'NOT met'})")


if __name__ == "__main__":
    main()
