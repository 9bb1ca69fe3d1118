"""Per-stage process CPU time and wall time of `HandTracker.observe`, frame by frame.

`StageClock` wraps the tracker's stage methods (on their classes, for the duration of a
``with`` block) and charges each call's time to its stage, exclusive of the wrapped
stages it calls (a cold search inside the model fit counts as the cold search only), so
that a frame's stages add up to its ``observe`` time. CPU time is each thread's own
(`time.thread_time`: the detector's second view may run on another thread), so the
stages' CPU adds up to the process's. Used by ``bench_perception.py
--breakdown`` to say where the slowest frames' time goes. A benchmark helper, not
library code.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

# (owner import path, attribute, stage label): the stages of one frame, in the order
# `HandTracker.observe` runs them; an owner is a class (its method) or a module (a
# function the tracker's modules call by their global name)
STAGES: tuple[tuple[str, str, str], ...] = (
    ("handbridge.vision.views:ViewProcessor", "blobs", "skin+blobs"),
    ("handbridge.vision.tracking:StereoBlobTracker", "step", "blob tracking"),
    ("handbridge.vision.views:ViewProcessor", "region", "contours+tips"),
    ("handbridge.vision.tracker", "match_contours", "matching"),
    ("handbridge.vision.association:TipAssociation", "link", "triangulation"),
    ("handbridge.vision.association:TipAssociation", "identify", "tip ids"),
    ("handbridge.vision.estimate:PalmSolver", "solve", "palm"),
    ("handbridge.vision.estimate:HandFilter", "update", "filter"),
    ("handbridge.vision.detector.mediapipe:MediaPipeDetector", "palms", "det: palm model"),
    ("handbridge.vision.detector.mediapipe:MediaPipeDetector", "landmarks", "det: landmarks"),
    ("handbridge.vision.detector.base:CheckedDetector", "detect", "det: image prep"),
    ("handbridge.vision.detector.base:CheckedDetector", "detect_views", "det: image prep"),
    ("handbridge.vision.detector.fusion", "pair_detections", "det: pairing"),
    ("handbridge.vision.detector.fusion:DetectorFusion", "transfer", "det: transfer"),
    ("handbridge.vision.detector.fusion:DetectorFusion", "start_pose", "det: seed IK"),
    ("handbridge.vision.detector.fusion:DetectorFusion", "step", "det: schedule"),
    ("handbridge.vision.detector.fusion:DetectorFusion", "rescue", "det: schedule"),
    ("handbridge.vision.detector.fusion:DetectorFusion", "resolve", "det: resolve"),
    ("handbridge.vision.views:ViewProcessor", "occluder", "fit: occluder"),
    ("handbridge.vision.fit_driver", "prepare_silhouette", "fit: silhouettes"),
    ("handbridge.vision.model_fit:SilhouetteFitter", "fit", "fit: warm fit"),
    ("handbridge.vision.fit_driver:FitDriver", "cold_starts", "fit: cold starts"),
    ("handbridge.vision.fit_driver:FitDriver", "cold_step", "fit: cold search"),
    ("handbridge.vision.model_fit:SilhouetteFitter", "partial", "fit: partial"),
    ("handbridge.vision.tip_verdict:TipJudge", "supported", "fit: evidence"),
    ("handbridge.vision.fit_driver:FitDriver", "update", "fit: other"),
    ("handbridge.vision.views:ViewProcessor", "adapt", "skin adapt"),
    ("handbridge.vision.tracker:HandTracker", "observe", "other"),
)


def _owner(path: str) -> Any:
    import importlib

    mod, _, cls = path.partition(":")
    m = importlib.import_module(mod)
    return getattr(m, cls) if cls else m


class StageClock:
    """Exclusive CPU (the calling thread's, `time.thread_time`) and wall time per stage
    of the current frame.

    ``frame`` maps a stage label to ``[cpu s, wall s]``; `take` returns it and starts
    the next frame.
    """

    def __init__(self) -> None:
        self.frame: dict[str, list[float]] = {}
        self._local = threading.local()  # each thread's stack of open calls
        self._lock = threading.Lock()

    def _timed(self, fn: Callable[..., Any], label: str) -> Callable[..., Any]:
        @functools.wraps(fn)
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            stack = self._local.__dict__.setdefault("stack", [])
            c0, w0 = time.thread_time(), time.perf_counter()
            stack.append([0.0, 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                child = stack.pop()
                dc, dw = time.thread_time() - c0, time.perf_counter() - w0
                with self._lock:
                    acc = self.frame.setdefault(label, [0.0, 0.0])
                    acc[0] += dc - child[0]
                    acc[1] += dw - child[1]
                if stack:
                    stack[-1][0] += dc
                    stack[-1][1] += dw

        return wrapped

    @contextmanager
    def installed(self) -> Iterator[StageClock]:
        """Wrap every stage in `STAGES` while the block runs."""
        saved = []
        try:
            for path, attr, label in STAGES:
                owner = _owner(path)
                fn = getattr(owner, attr, None)
                if fn is None:  # a stage this version of the tracker does not have
                    continue
                own = attr in vars(owner)
                saved.append((owner, attr, fn, own))
                setattr(owner, attr, self._timed(fn, label))
            yield self
        finally:
            for owner, attr, fn, own in reversed(saved):
                if own:
                    setattr(owner, attr, fn)
                else:  # inherited: the base's method shows through again
                    delattr(owner, attr)

    def take(self) -> dict[str, list[float]]:
        """This frame's stages; the clock starts the next frame."""
        with self._lock:
            out, self.frame = self.frame, {}
        return out


def tail_table(
    frames: list[dict[str, list[float]]],
    kinds: list[str],
    names: list[str] | None = None,
    q: float = 95.0,
) -> str:
    """Where the time of the frames at or above the ``q``-th percentile of CPU time goes.

    Args:
        frames: per frame, the stage clock's ``{label: [cpu s, wall s]}``.
        kinds: per frame, what kind of frame it was (e.g. "detector, warm").
        names: per frame, its name (sequence and frame number) for the list of the
            tail's frames, or None.
        q: the percentile that starts the tail.

    Returns:
        a table: per stage, the tail frames' mean CPU and wall [ms] and the share of
        their CPU time; the median frame's for comparison; then the tail's frames by kind.
    """
    cpu = np.array([sum(v[0] for v in f.values()) for f in frames])
    wall = np.array([sum(v[1] for v in f.values()) for f in frames])
    cut = float(np.percentile(cpu, q))
    tail = np.flatnonzero(cpu >= cut)
    labels = list(dict.fromkeys(label for _, _, label in STAGES))
    lines = [
        f"p{q:.0f} of observe CPU {cut * 1e3:.2f} ms (median {np.median(cpu) * 1e3:.2f}; wall "
        f"p{q:.0f} {np.percentile(wall, q) * 1e3:.2f}, median {np.median(wall) * 1e3:.2f}); "
        f"the {len(tail)} frames at or above it, per stage (exclusive), against all frames:",
        f"{'stage':>18} {'tail cpu':>9} {'tail wall':>9} {'share':>6} {'all cpu':>8} "
        f"{'all wall':>8}",
    ]
    total = float(cpu[tail].sum())
    for label in labels:
        c = np.array([f.get(label, [0.0, 0.0])[0] for f in frames])
        w = np.array([f.get(label, [0.0, 0.0])[1] for f in frames])
        if not (c.any() or w.any()):
            continue
        lines.append(
            f"{label:>18} {c[tail].mean() * 1e3:9.2f} {w[tail].mean() * 1e3:9.2f} "
            f"{100 * c[tail].sum() / max(total, 1e-12):5.1f}% {c.mean() * 1e3:8.2f} "
            f"{w.mean() * 1e3:8.2f}"
        )
    by_kind: dict[str, list[float]] = {}
    for i, k in enumerate(kinds):
        by_kind.setdefault(k, []).append(float(cpu[i]))
    lines.append(f"{'frame kind':>28} {'frames':>6} {'in tail':>7} {'cpu med':>8} {'cpu p95':>8}")
    tail_set = set(tail.tolist())
    for k, v in sorted(by_kind.items()):
        n_tail = sum(1 for i, kk in enumerate(kinds) if kk == k and i in tail_set)
        lines.append(
            f"{k:>28} {len(v):6d} {n_tail:7d} {np.median(v) * 1e3:8.2f} "
            f"{np.percentile(v, 95) * 1e3:8.2f}"
        )
    if names is not None:
        slow = sorted(tail, key=lambda i: -cpu[i])
        lines.append("tail frames: " + ", ".join(
            f"{names[i]} ({kinds[i]}) {cpu[i] * 1e3:.1f}" for i in slow
        ))  # fmt: skip
    return "\n".join(lines)


def frame_kind(stages: dict[str, list[float]]) -> str:
    """What ran on a frame, from its stages: the detector (with the palm model: a
    whole-image search; else a crop), the fit warm or cold (the spread cold search)."""
    det = (
        "det search"
        if "det: palm model" in stages
        else "det crop"
        if "det: landmarks" in stages
        else "no det"
    )
    fit = (
        "cold search"
        if "fit: cold search" in stages
        else "fit"
        if "fit: warm fit" in stages
        else "no fit"
    )
    return f"{det}, {fit}"
