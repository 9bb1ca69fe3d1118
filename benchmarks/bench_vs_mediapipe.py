"""Our tracker against MediaPipe Hands run on each camera and triangulated, same frames.

Sequences the tests do not use (seeds 9101+): handbridge renders at hand lengths 0.15-0.22
m, both sides, clutter and plain backgrounds, grasped objects; and a hand model that is
not ours (`capsule_hand`: capsules between the real keypoints of
``../shared/data/human_hand_keypoints_right.npy``, a convex palm, a sleeve, a moving
wrist; a benchmark input only). The tracker runs with its defaults and is never told the
hand's size (its side is given, as a user's config says which hand).

Per sequence and runner it prints: ``vis%`` the fraction of fingertips visible in both
views (ground truth) that are reported this frame (ours: a measured value, from the
contour, the fit or the detector; MediaPipe: a triangulated tip), the median and p90 3D
error of all reported tips [mm], the median of the tips the contour tracker reports as
seen (``seen50``; for MediaPipe, its error on those same tips), the palm (wrist) error
[mm], the wall time per stereo pair [ms] (median; this process, so ratios between
runners are comparable, absolute figures depend on the machine's load), and for the
fused tracker the detector's time on the frames it ran (``det ms``, median) and on how
many frames it ran (``runs``). Then, per sequence, the issue's goals for the fused
tracker against MediaPipe-stereo.

With ``--why``, per sequence and tracker: the reported tips' error by source (and, for a
fitted tip the evidence tests withheld but the outline rule reports, ``fit/outlined``),
and the visible tips not reported by the stage that withheld them (`FitDriver.last_verdict`:
off a hand mask, beside an object without the outline, crossed, fitted into another
finger's tip, not a fitted finger of a partial fit, no accepted fit, waiting after a failed
cold search; no hand; leaving the view), each with the error of the value the tracker
holds for them.

    python -m benchmarks.bench_vs_mediapipe [--frames 30] [--runners contour,fused,mediapipe]
        [--why]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from handbridge.hand.joints import TIP_INDICES

sys.path.insert(0, str(Path(__file__).resolve().parent))

TIPS = np.array(TIP_INDICES)


# name -> renderer fields (hand sizes 0.15-0.22 m, both sides, backgrounds, objects).
def _seq(
    sequence: str, side: str, length: float, background: str, seed: int, obj: bool
) -> dict[str, Any]:
    return dict(
        sequence=sequence,
        side=side,
        hand_length=length,
        background=background,
        seed=seed,
        with_object=obj,
    )


SEQUENCES: dict[str, dict[str, Any]] = {
    "waving-R15-clutter": _seq("waving", "right", 0.15, "clutter", 9101, False),
    "pinch+obj-L21-clutter": _seq("pinch_grasp", "left", 0.21, "clutter", 9102, True),
    "power+obj-R18-plain": _seq("power_grasp", "right", 0.18, "plain", 9103, True),
    "rotating-L22-clutter": _seq("rotating", "left", 0.22, "clutter", 9104, False),
    "random-R17-clutter": _seq("random", "right", 0.17, "clutter", 9105, False),
    "moving+obj-L16-plain": _seq("moving_object", "left", 0.16, "plain", 9106, True),
}
CAPSULE = "capsule-real-R19-clutter"


@dataclass
class Score:
    """Accumulated per-runner results of one sequence."""

    visible: int = 0
    visible_reported: int = 0
    err: list[float] = field(default_factory=list)
    seen_err: list[float] = field(default_factory=list)
    palm: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    det_ms: list[float] = field(default_factory=list)
    sources: dict[str, int] = field(default_factory=dict)
    # reason -> errors [m] of the visible tips withheld for it (`--why`); source -> errors
    # of the reported tips by source
    withheld: dict[str, list[float]] = field(default_factory=dict)
    by_source: dict[str, list[float]] = field(default_factory=dict)

    def row(self) -> tuple[float, ...]:
        e = np.array(self.err) * 1e3
        s = np.array(self.seen_err) * 1e3
        p = np.array(self.palm) * 1e3
        pct = 100.0 * self.visible_reported / self.visible if self.visible else np.nan
        med = lambda a: float(np.median(a)) if len(a) else np.nan  # noqa: E731
        p90 = float(np.percentile(e, 90)) if len(e) else np.nan
        return pct, med(e), p90, med(s), med(p), med(self.ms), med(self.det_ms)


def _frames(name: str, n: int, rig: Any) -> list[tuple[Any, Any]]:
    """(frame without truth, truth) pairs of one sequence."""
    if name == CAPSULE:
        from capsule_hand import CapsuleHandSource

        return list(CapsuleHandSource(rig, frames=n, stride=5, background="clutter"))
    from handbridge.render.source import SyntheticConfig, SyntheticSource

    with SyntheticSource(SyntheticConfig(frames=n, **SEQUENCES[name]), rig=rig) as src:
        return [(f.without_truth(), f.truth) for f in src]


def _oracle_model(name: str, side: str, length: float | None) -> Any:
    """The hand model of the drawn hand's own proportions (``--oracle-bones``): for the
    capsule hand its median bones and palm layout over the recording, else None (our
    renders are drawn with the default model at their length)."""
    if name != CAPSULE or length is None:
        return None
    from capsule_hand import hand_keypoints

    from handbridge.hand import HandModel

    default = HandModel.default(side=side, hand_length=length)  # type: ignore[arg-type]
    return default.fit(hand_keypoints(length), "segments")


def _side(name: str) -> str:
    return "right" if name == CAPSULE else str(SEQUENCES[name]["side"])


class MediaPipeStereo:
    """The peer: MediaPipe per view (crop tracking from the last frame) + triangulation."""

    def __init__(self, rig: Any, side: str, detector: Any) -> None:
        self.rig, self.side, self.det = rig, side, detector
        self.last: list[Any] = [None, None]
        self.wrist: np.ndarray | None = None

    def observe(self, frame: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from handbridge.vision.detector import pair_detections

        views = [
            self.det.detect(img, hint)
            for img, hint in zip((frame.left, frame.right), self.last, strict=True)
        ]
        res = pair_detections(self.rig, views[0], views[1], near=self.wrist, side=self.side)  # type: ignore[arg-type]
        if res.detection is None:
            self.last = [v[0] if v else None for v in views]
            return np.full((5, 3), np.nan), np.zeros(5, bool), np.full(3, np.nan)
        d = res.detection
        self.last = [d.left, d.right]
        self.wrist = d.wrist
        return d.keypoints[TIPS], d.valid[TIPS], d.keypoints[0]


def _why(tracker: Any, obs: Any) -> list[str]:
    """Per tip, the stage that decided it this frame (for the withheld tips: why)."""
    if not obs.has_hand:
        return ["no_hand"] * 5
    if "leaving_view" in obs.flags:
        return ["leaving_view"] * 5
    fit = getattr(tracker, "_fit", None)
    return list(fit.last_verdict) if fit is not None else ["no_fit"] * 5


def _tracker_step(
    tracker: Any, frame: Any, det_ms: list[float], why: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    fusion = getattr(tracker, "fusion", None)
    runs = fusion.runs if fusion is not None else 0
    fit = getattr(tracker, "_fit", None)
    if fit is not None:
        fit.last_verdict = ("no_fit",) * 5
    obs = tracker.observe(frame)
    why[:] = _why(tracker, obs)
    if fusion is not None and fusion.runs > runs:  # the detector ran on this frame
        det_ms.append(obs.timings["detector"] * 1e3)
    if not obs.has_hand:
        return (
            np.full((5, 3), np.nan),
            np.zeros(5, bool),
            np.zeros(5, bool),
            np.full(3, np.nan),
            ["none"] * 5,
        )
    sources = list(getattr(obs, "tips_source", ("contour",) * 5))
    if hasattr(obs, "tips_source"):
        reported = np.array([s in ("contour", "fit", "detector") for s in sources])
    else:
        reported = obs.tips_seen.copy()
        sources = ["contour" if s else "predicted" for s in obs.tips_seen]
    return obs.tips, reported, obs.tips_seen.copy(), obs.palm_position, sources


def _print_why(scores: dict[str, Score]) -> None:
    """The `--why` table: per tracker, reported tips by source and withheld visible tips
    by reason, each with the count and the median and p90 error [mm] of the value held
    (``nan``: the tracker held no value)."""

    def stats(errs: list[float]) -> str:
        e = np.array(errs) * 1e3
        f = e[np.isfinite(e)]
        if not len(f):
            return f"{len(e):5d}    nan    nan"
        return f"{len(e):5d} {np.median(f):6.2f} {np.percentile(f, 90):6.2f}"

    for runner, sc in scores.items():
        if runner == "mediapipe":
            continue
        for label, table in (("reported", sc.by_source), ("withheld", sc.withheld)):
            for key, errs in sorted(table.items()):
                print(f"    {runner:>8} {label} {key:>13} {stats(errs)}")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sequences", default=",".join([*SEQUENCES, CAPSULE]))
    ap.add_argument("--runners", default="contour,fused,mediapipe")
    ap.add_argument(
        "--oracle-length",
        action="store_true",
        help="tell the tracker the true hand length (what a perfect hand-size estimate "
        "would give; not the acceptance setting, where the size is never given)",
    )
    ap.add_argument(
        "--oracle-bones",
        action="store_true",
        help="track with the drawn hand's own bone lengths and palm layout (its median "
        "bones over the recording, `HandModel.fit(..., 'segments')`) and its true length, "
        "no size estimate: what a perfect proportions estimate would give; handbridge's "
        "renders are drawn with the model itself, so there it equals --oracle-length",
    )
    ap.add_argument(
        "--no-estimate",
        action="store_true",
        help="track with the default 0.18 m hand and no online size estimate (what the "
        "tracker did before the estimate)",
    )
    ap.add_argument(
        "--gate-wrist-offset",
        type=float,
        default=None,
        help="the fused tracker's hand-region wrist cut this many palm lengths beyond the "
        "detector's wrist keypoint (`HandRegionConfig.wrist_offset`; default: the tracker's): "
        "on the capsule hand the detector's wrist lies up the palm and the cut takes the "
        "heel of the palm, and the palm rim's wrist end with it, off the silhouette",
    )
    ap.add_argument(
        "--why",
        action="store_true",
        help="per sequence and tracker, why the visible tips not reported were withheld "
        "(the stage that decided: no hand, leaving view, the fit's evidence checks, no "
        "accepted fit) and how far off the value the tracker holds for them is; and the "
        "reported tips' error by source",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.stereo import default_rig
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.detector import make_detector
    from handbridge.vision.hand_region import HandRegionConfig

    rig = default_rig()
    runners = args.runners.split(",")
    bad = set(runners) - {"contour", "fused", "mediapipe"}
    names = args.sequences.split(",")
    unknown = set(names) - {*SEQUENCES, CAPSULE}
    if bad or unknown or args.frames < 5:
        raise SystemExit(
            f"bad --runners {sorted(bad)} / --sequences {sorted(unknown)} / --frames {args.frames}"
        )
    from handbridge.vision.detector.mediapipe import MediaPipeConfig

    # the fused tracker's detector as `track --detector mediapipe` makes it (the lite
    # landmark model); the peer runs MediaPipe's default, the full model
    detector = make_detector("mediapipe") if "fused" in runners else None
    peer = (
        make_detector("mediapipe", MediaPipeConfig(track_model="full", search_model="full"))
        if "mediapipe" in runners
        else None
    )

    def make(runner: str, side: str, length: float | None = None, name: str = "") -> Any:
        if runner == "mediapipe":
            return MediaPipeStereo(rig, side, peer)
        # as `track` runs without --hand-length: the size measured online
        cfg = TrackerConfig(side=side, estimate_size=not args.no_estimate)  # type: ignore[arg-type]
        if (args.oracle_length or args.oracle_bones) and length is not None:
            cfg = TrackerConfig(side=side, hand_length=length)  # type: ignore[arg-type]
        if args.gate_wrist_offset is not None:
            cfg = replace(cfg, gate=HandRegionConfig(wrist_offset=args.gate_wrist_offset))
        model = _oracle_model(name, side, length) if args.oracle_bones else None
        if runner == "fused":
            return HandTracker(rig, cfg, model=model, detector=detector)  # type: ignore[call-arg]
        return HandTracker(rig, cfg, model=model)

    # Warm-up: compiled kernels load, first-call costs (not scored).
    warm = _frames(names[0], 5, rig)
    for runner in runners:
        r = make(runner, _side(names[0]))
        for f, _ in warm:
            r.observe(f)
    results: dict[str, dict[str, Score]] = {}
    for name in names:
        frames = _frames(name, args.frames, rig)
        side = _side(name)
        length = 0.19 if name == CAPSULE else float(SEQUENCES[name]["hand_length"])
        insts = {r: make(r, side, length, name) for r in runners}
        scores = {r: Score() for r in runners}
        for frame, truth in frames:
            vis = truth.visible_left[TIPS] & truth.visible_right[TIPS]
            true_tips = truth.keypoints_left[TIPS]
            seen_contour = None
            why: list[str] = ["none"] * 5
            for runner in runners:
                sc = scores[runner]
                t0 = time.perf_counter()
                if runner == "mediapipe":
                    tips, reported, wrist = insts[runner].observe(frame)
                    seen, sources = reported, ["detector"] * 5
                else:
                    tips, reported, seen, wrist, sources = _tracker_step(
                        insts[runner], frame, sc.det_ms, why
                    )
                sc.ms.append((time.perf_counter() - t0) * 1e3)
                if runner == "contour":
                    seen_contour = seen
                err = np.linalg.norm(tips - true_tips, axis=1)
                sc.visible += int(vis.sum())
                sc.visible_reported += int((vis & reported).sum())
                sc.err.extend(err[reported].tolist())
                own_seen = (
                    seen_contour if runner == "mediapipe" and seen_contour is not None else seen
                )
                sc.seen_err.extend(err[own_seen & np.isfinite(err)].tolist())
                if np.isfinite(wrist).all():
                    sc.palm.append(float(np.linalg.norm(wrist - truth.keypoints_left[0])))
                for s, rep in zip(sources, reported, strict=True):
                    if rep:
                        sc.sources[s] = sc.sources.get(s, 0) + 1
                if runner != "mediapipe":
                    for i in range(5):
                        if reported[i]:
                            key = (
                                sources[i]
                                if why[i] in ("contour", "fit")
                                else f"{sources[i]}/{why[i]}"
                            )
                            sc.by_source.setdefault(key, []).append(float(err[i]))
                        elif vis[i]:
                            e = float(err[i]) if np.isfinite(err[i]) else np.nan
                            sc.withheld.setdefault(why[i], []).append(e)
        results[name] = scores
        n_vis = scores[runners[0]].visible
        print(f"\n{name}: {len(frames)} frames, {n_vis} tips visible in both views")
        cols = ("vis%", "err50", "err90", "seen50", "palm50", "ms", "det ms", "runs")
        print(f"{'runner':>10} " + " ".join(f"{c:>6}" for c in cols) + "  sources")
        for runner in runners:
            pct, e50, e90, s50, p50, ms, dms = scores[runner].row()
            runs = len(scores[runner].det_ms)
            src = " ".join(f"{k}:{v}" for k, v in sorted(scores[runner].sources.items()))
            vals = f"{pct:6.1f} {e50:6.2f} {e90:6.2f} {s50:6.2f} {p50:6.2f} {ms:6.1f}"
            vals += f" {dms:6.1f} {runs:6d}"
            print(f"{runner:>10} {vals}  {src}")
        if args.why:
            _print_why(scores)
        sys.stdout.flush()
    if {"mediapipe"} <= set(runners):
        ours = "fused" if "fused" in runners else "contour"
        print(
            f"\ngoals ({ours} vs mediapipe): vis% >= 98, err50 <= mp/2, err90 <= mp, "
            "seen50 <= 2.5 mm (n/a: mediapipe reported no tip)"
        )
        for name, scores in results.items():
            pct, e50, e90, s50, *_ = scores[ours].row()
            _, m50, m90, *_ = scores["mediapipe"].row()
            # a peer that reports no tip gives no figure to compare with: "n/a", not met
            peer = np.isfinite(m50)
            checks = (
                pct >= 98.0,
                e50 <= 0.5 * m50 if peer else None,
                e90 <= m90 if peer else None,
                s50 <= 2.5,
            )
            marks = " ".join("n/a" if c is None else "ok " if c else "NO " for c in checks)
            figs = f"{pct:.1f}%, {e50:.2f} vs {m50:.2f}, {e90:.2f} vs {m90:.2f}, {s50:.2f}"
            print(f"{name:>26}  {marks}  ({figs})")
    print("units: tip and palm errors [mm], time [ms] per stereo pair")


if __name__ == "__main__":
    main()
