"""Two-hand tracking on bimanual renders against the same motion rendered one hand at a
time (issue 18's acceptance): per hand, the median error of the measured fingertips,
identity swaps, the tips hidden behind the other hand (flagged, or measured on the
wrong hand), and the perception time of two hands against one, all in one run.

    python3 -m benchmarks.bench_bimanual                   # the full table
    python3 -m benchmarks.bench_bimanual --frames 20 --sequences crossing --cases 11/0.18:0.18/plain

For each (sequence, seed, hand lengths, background) it renders the two hands together
(`BimanualSource`) and each hand of the same motion alone (``only_hand``), tracks the
pair with `BimanualTracker` and each single-hand render with a `HandTracker` of that
side (the same settings), and scores against the renderer's exact truth. Seeds 11+ are
not used by the tests. ``cost``: the case's two-hand mean CPU time per frame over one
hand's (both hands alone, pooled); the perception table gives the median, p95 and mean
over all cases. Units: millimetres, milliseconds.

A swap: a hand reported (``has_hand``) whose wrist lies nearer the other hand's true
wrist than its own and over 5 cm from its own. Off: a hand reported whose wrist lies over
5 cm from its own true wrist and that is not a swap (a fit on something that is not that
hand: the object, part of the other hand, the background). A hidden tip: not visible in at least one
camera (the other hand or the object in front); "wrong" when reported seen more than
2 cm from its own true tip and nearer another hand's tip than its own.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TIPS = [4, 8, 12, 16, 20]


@dataclass
class Score:
    """Accumulated scores of one hand over one or more runs."""

    errors: list[float] = field(default_factory=list)  # [m] measured tips
    frames: int = 0
    frames_with_hand: int = 0
    swaps: int = 0
    off: int = 0  # frames reported > 5 cm from its own wrist that are not swaps
    hidden: int = 0
    hidden_flagged: int = 0
    hidden_wrong: int = 0
    times: list[float] = field(default_factory=list)  # [s] perception per frame (wall)
    cpu: list[float] = field(default_factory=list)  # [s] perception per frame (CPU time)

    def median_mm(self) -> float:
        return float(np.median(self.errors) * 1e3) if self.errors else float("nan")


def _score(obs: Any, own: Any, other: Any | None, s: Score) -> None:
    """Score one hand's observation against its truth ``own`` (and the other hand's)."""
    s.frames += 1
    if not obs.has_hand:
        return
    s.frames_with_hand += 1
    gt = own.tips_left
    seen = np.asarray(obs.tips_seen)
    err = np.linalg.norm(np.asarray(obs.tips) - gt, axis=1)
    s.errors.extend(err[seen].tolist())
    if other is not None:
        w = np.asarray(obs.palm_pose)[:3, 3]
        d_own = float(np.linalg.norm(w - own.wrist_pose_left[:3, 3]))
        d_other = float(np.linalg.norm(w - other.wrist_pose_left[:3, 3]))
        if d_other < d_own and d_own > 0.05:
            s.swaps += 1
        elif d_own > 0.05:
            s.off += 1
        hidden = ~(own.visible_left[TIPS] & own.visible_right[TIPS])
        s.hidden += int(hidden.sum())
        s.hidden_flagged += int((hidden & ~seen).sum())
        to_other = np.linalg.norm(
            np.asarray(obs.tips)[:, None, :] - other.tips_left[None, :, :], axis=2
        ).min(axis=1)
        wrong = hidden & seen & (err > 0.02) & (to_other < err)
        s.hidden_wrong += int(wrong.sum())


def run_case(
    sequence: str,
    seed: int,
    lengths: tuple[float, float],
    background: str,
    frames: int,
    both: tuple[Score, Score],
    alone: tuple[Score, Score],
    detector: str = "none",
) -> None:
    """Render and track one case, adding to ``both`` (two-hand) and ``alone`` scores
    (``detector``: the keypoint detector of every tracker, `make_detector`'s name)."""
    from handbridge.render import BimanualConfig as RenderConfig
    from handbridge.render import BimanualSource
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
    from handbridge.vision.detector import make_detector

    base = dict(sequence=sequence, frames=frames, seed=seed, hand_lengths=lengths)
    base["background"] = background
    tracker = BimanualTracker(
        _rig(),
        BimanualConfig(),
        models=(_model("left", lengths[0]), _model("right", lengths[1])),
        detector=make_detector(detector),
    )
    with BimanualSource(RenderConfig(**base)) as src:  # type: ignore[arg-type]
        for fr in src:
            truth = fr.truth
            bare = fr.without_truth()
            c0 = time.process_time()
            obs = tracker.observe(bare)
            cpu = time.process_time() - c0
            t = obs.timings["total"]
            for h in (0, 1):
                _score(obs.hands[h], truth.hands[h], truth.hands[1 - h], both[h])
                both[h].times.append(t)
                both[h].cpu.append(cpu)
    for h, side in enumerate(("left", "right")):
        single = HandTracker(
            _rig(),
            TrackerConfig(side=side, hand_length=lengths[h]),
            model=_model(side, lengths[h]),
            detector=make_detector(detector),
        )
        with BimanualSource(RenderConfig(**base, only_hand=side)) as src:  # type: ignore[arg-type]
            for fr in src:
                bare = fr.without_truth()
                c0 = time.process_time()
                o = single.observe(bare)
                alone[h].cpu.append(time.process_time() - c0)
                _score(o, fr.truth, None, alone[h])
                alone[h].times.append(o.timings["total"])


def _rig() -> Any:
    from handbridge.stereo.defaults import default_rig

    return default_rig()


def _model(side: str, length: float) -> Any:
    from handbridge.hand import HandModel

    return HandModel.default(side=side, hand_length=length)  # type: ignore[arg-type]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sequences", default="wave_and_pinch,handover,crossing,occlusion,touching")
    ap.add_argument(
        "--cases",
        default="11/0.18:0.18/plain,12/0.16:0.2/clutter,13/0.2:0.17/plain",
        help="seed/left:right lengths [m]/background, comma list (each with every sequence)",
    )
    ap.add_argument(
        "--frames", type=int, default=0, help="frames per case (0: one period of the sequence)"
    )
    ap.add_argument("--detector", default="none", help="keypoint detector: none, auto, ...")
    args = ap.parse_args(argv)
    from handbridge.render.bimanual_sequences import BIMANUAL_PERIOD

    os.environ.setdefault("MUJOCO_GL", "egl")
    rows = []
    total_both = (Score(), Score())
    total_alone = (Score(), Score())
    # warm-up, untimed: the first frames of a process pay for loading the compiled
    # kernels and first calls, which would fall on the two-hand run (it runs first)
    seq0 = args.sequences.split(",")[0]
    seed0, ls0, bg0 = args.cases.split(",")[0].split("/")
    lens0 = tuple(float(x) for x in ls0.split(":"))
    warm = ((Score(), Score()), (Score(), Score()))
    run_case(seq0, int(seed0), lens0, bg0, 3, warm[0], warm[1], args.detector)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    for seq in args.sequences.split(","):
        frames = args.frames or round(BIMANUAL_PERIOD[seq] * 15.0)
        for case in args.cases.split(","):
            seed_s, ls, bg = case.split("/")
            seed = int(seed_s)
            a, b = (float(x) for x in ls.split(":"))
            both = (Score(), Score())
            alone = (Score(), Score())
            run_case(seq, seed, (a, b), bg, frames, both, alone, args.detector)
            rows.append((seq, seed, f"{a:.2f}:{b:.2f}", bg, both, alone))
            for h in (0, 1):
                for tot, part in ((total_both[h], both[h]), (total_alone[h], alone[h])):
                    for k, v in vars(part).items():
                        setattr(tot, k, getattr(tot, k) + v)
    head = (
        f"{'sequence':<15}{'seed':>5}{'lengths':>11}{'bg':>8} {'hand':<6}"
        f"{'2h med':>8}{'1h med':>8}{'ratio':>7}{'found':>7}{'swaps':>6}{'off':>5}"
        f"{'hidden':>7}{'flag':>6}{'wrong':>6}{'cost':>6}"
    )
    print(head)
    print("-" * len(head))
    for seq, seed, ls, bg, both, alone in [*rows, ("ALL", "", "", "", total_both, total_alone)]:
        # the case's perception cost: two hands' mean CPU time per frame over one hand's
        # (both hands' frames alone pooled)
        one = [*alone[0].cpu, *alone[1].cpu]
        cost = float(np.mean(both[0].cpu) / np.mean(one)) if one and both[0].cpu else np.nan
        for h, name in enumerate(("left", "right")):
            m2, m1 = both[h].median_mm(), alone[h].median_mm()
            found = f"{both[h].frames_with_hand}/{both[h].frames}"
            print(
                f"{seq:<15}{seed!s:>5}{ls:>11}{bg:>8} {name:<6}{m2:>8.1f}{m1:>8.1f}"
                f"{m2 / m1:>7.2f}{found:>7}{both[h].swaps:>6}"
                f"{both[h].off:>5}{both[h].hidden:>7}"
                f"{both[h].hidden_flagged:>6}{both[h].hidden_wrong:>6}{cost:>6.2f}"
            )
    print()
    # mean: the frames' total time (two hands in a frame against the same frame of each
    # hand alone, both hands' frames pooled)
    print(f"{'perception [ms]':<34}{'median':>8}{'p95':>8}{'mean':>8}")
    for clock, attr in (("wall", "times"), ("CPU", "cpu")):
        t2 = np.array(getattr(total_both[0], attr))
        t1 = np.concatenate([getattr(total_alone[0], attr), getattr(total_alone[1], attr)])
        for name, ts in ((f"two hands (one frame, {clock})", t2), (f"one hand ({clock})", t1)):
            print(
                f"{name:<34}{np.median(ts) * 1e3:>8.1f}{np.percentile(ts, 95) * 1e3:>8.1f}"
                f"{np.mean(ts) * 1e3:>8.1f}"
            )
        print(
            f"{'ratio two / one (' + clock + ')':<34}{np.median(t2) / np.median(t1):>8.2f}"
            f"{np.percentile(t2, 95) / np.percentile(t1, 95):>8.2f}"
            f"{np.mean(t2) / np.mean(t1):>8.2f}"
        )
    print(
        f"\n{len(rows)} cases (one period each unless --frames), {time.perf_counter() - t0:.0f} s; "
        f"load {os.getloadavg()[0]:.1f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
