"""The skin and contour stage on real images, against the keypoint detector's word.

Input: the real hand video of ``../shared/data`` (one camera, 1280x720, office
background, bare forearm), used per view. Per frame the MediaPipe detector
(`handbridge.vision.detector`) runs on the whole image (``det%`` hands found, ``det ms``)
and, as the tracker's fusion runs it, with the previous frame's keypoints as a hint
(``hint%``, ``hint ms``). Its keypoints stand in for ground truth:

- the hand's extent (`hand_labels.on_hand`): the keypoints' hull dilated by one finger
  width (0.8 of the knuckle spacing), this frame's detection;
- skin labels (`hand_labels.skin_labels`): skin on the palm polygon and along the finger
  bones, non-skin beyond three finger widths of the hull (the forearm band left out);
- open-hand frames (`hand_labels.is_open_hand`): all five fingers straight (tip-to-base
  distance >= 0.9 of the bones' length) and the centre lines of neighbouring fingers'
  outer two bones >= 1.2 finger widths apart (each finger separate in the silhouette).

Per skin model (the shipped one, and each ``--skin``) and frame set (all frames, the
skin training split's frames, its held-out frames, open-hand frames) it prints: ``skin%``
the image marked skin (whole-image segmentation) and ``img on%`` the share of it on the
hand; ``ungated on%`` the hand mask of the per-view stage (`views.ViewProcessor`) without
a hand region (the blob overlapping the hand most: its best case) on the hand, and
``gated on%`` (mean; ``>=90%`` the frames at or above 90 %) with the region of the
previous frame's detection (`hand_region`: hull dilated by ``--margin`` finger widths,
cut ``--wrist-offset`` palm lengths beyond the wrist; by default the tracker's settings,
`HandRegionConfig`), as the tracker gates; the
2D fingertips of the gated stage against the detector's on open-hand frames (one-to-one,
pairs within 1.5 finger widths; ``tip50``/``tip90`` [px] for the tip circles' centres, where
MediaPipe puts its tip keypoint, ``apex50`` for the contour's extreme points, ``tips%``
the detector's tips paired); ``P``/``R`` the whole-image skin precision and recall
against the labels; ``ms ungated``/``ms gated`` the per-view stage's time per frame
(median; gated includes building the region's mask). Timings are this process's and
depend on the machine's load; compare them within one run.

    python -m benchmarks.bench_real_images [--stride 3] [--skin my_skin.npz ...]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handbridge.vision import SkinModel, TrackerConfig
from handbridge.vision.detector import Detection, make_detector
from handbridge.vision.hand_labels import (
    is_open_hand,
    label_precision_recall,
    match_tips,
    on_hand,
    skin_labels,
)
from handbridge.vision.hand_region import HandRegion, HandRegionConfig, hand_region
from handbridge.vision.skin import AdaptiveSkin
from handbridge.vision.skin_real import SPLITS, read_frames, split_frames
from handbridge.vision.views import View, ViewProcessor

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "human_hand_video.mp4"
TIP_GATE = 1.5
"""[finger widths] a contour tip farther than this from the detector's is not paired."""
_TIP_RADIUS = 0.01  # [m] a nominal tip radius: with _DEPTH it sets the px radius below
_DEPTH = 0.5


@dataclass
class FrameResult:
    """One frame's figures for one skin model (NaN: not measured)."""

    skin_frac: float = np.nan
    img_on: float = np.nan
    ungated_on: float = np.nan
    gated_on: float = np.nan
    precision: float = np.nan
    recall: float = np.nan
    tips_centre: np.ndarray = field(default_factory=lambda: np.full(5, np.nan))
    tips_apex: np.ndarray = field(default_factory=lambda: np.full(5, np.nan))
    ms_ungated: float = np.nan
    ms_gated: float = np.nan
    open_hand: bool = False


_SCALARS = ("skin_frac", "img_on", "ungated_on", "gated_on", "precision", "recall")
_SCALARS += ("ms_ungated", "ms_gated")


def on_fraction(view: View, truth: np.ndarray) -> float:
    """Share of a view's hand mask on the hand (``truth`` (H, W) bool)."""
    if view.mask is None or not view.mask.any():
        return np.nan
    x0, y0 = view.origin
    h, w = view.mask.shape
    return float((view.mask & truth[y0 : y0 + h, x0 : x0 + w]).sum() / view.mask.sum())


def stage(
    image: np.ndarray, skin: SkinModel, width: float, frame: int, gate: HandRegion | None
) -> tuple[ViewProcessor, list[View]]:
    """The per-view stage on one image: every blob's region (ungated), or the largest
    blob's in ``gate``; ``width`` [px] the hand's finger width (the tip radius)."""
    cfg = TrackerConfig(adapt=False)
    focal = 0.5 * width * _DEPTH / _TIP_RADIUS  # the tip radius in px: half a finger
    vp = ViewProcessor(cfg, AdaptiveSkin(skin, cfg.skin), focal, _TIP_RADIUS)
    blobs = vp.blobs(image, frame, gate)
    if gate is not None:
        blobs = blobs[:1]
    return vp, [vp.region(image, b, _DEPTH, gate=gate) for b in blobs]


def measure(
    image: np.ndarray,
    kp: np.ndarray,
    prev: np.ndarray,
    skin: SkinModel,
    frame: int,
    region: HandRegionConfig | None = None,
) -> FrameResult:
    """One frame's figures for ``skin``: ``kp`` this frame's keypoints, ``prev`` the
    previous frame's (the gate, shaped by ``region``)."""
    r = FrameResult()
    shape = image.shape[:2]
    truth = on_hand(kp).mask(shape)
    seg = skin.segment(image)
    r.skin_frac = float(seg.mean())
    r.img_on = float((seg & truth).sum() / max(seg.sum(), 1))
    r.precision, r.recall = label_precision_recall(seg, skin_labels(kp, shape))
    width = hand_region(kp).finger_width
    t0 = time.perf_counter()
    _, views = stage(image, skin, width, frame, None)
    r.ms_ungated = (time.perf_counter() - t0) * 1e3
    fr = [on_fraction(v, truth) for v in views]
    overlap = [
        0.0 if np.isnan(f) or v.mask is None else f * float(v.mask.sum())
        for f, v in zip(fr, views, strict=True)
    ]
    if views and max(overlap) > 0:
        r.ungated_on = fr[int(np.argmax(overlap))]
    t0 = time.perf_counter()
    gate = hand_region(prev, region)
    _, gated = stage(image, skin, width, frame, gate)
    r.ms_gated = (time.perf_counter() - t0) * 1e3
    if gated:
        v = gated[0]
        r.gated_on = on_fraction(v, truth)
        r.open_hand = is_open_hand(kp)
        if r.open_hand and len(v.tips.apex):
            r.tips_centre = match_tips(kp, v.tips.centre, TIP_GATE * width).distance
            r.tips_apex = match_tips(kp, v.tips.apex, TIP_GATE * width).distance
    return r


def _q(a: np.ndarray, p: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, p)) if a.size else np.nan


def table(name: str, rows: dict[str, list[FrameResult]], det: dict[str, np.ndarray]) -> str:
    """One frame set's table: a row per skin model."""
    head = (
        f"{'skin model':>22} {'n':>4} {'det%':>5} {'det ms':>6} {'hint%':>5} {'hint ms':>7} "
        f"{'skin%':>5} {'img on%':>7} {'ungated on%':>11} {'gated on%':>9} {'>=90%':>5} "
        f"{'tip50':>5} {'tip90':>5} {'apex50':>6} {'tips%':>5} {'P':>5} {'R':>5} "
        f"{'ms ungated':>10} {'ms gated':>8}"
    )
    lines = [f"\n{name}", head, "-" * len(head)]
    for model, res in rows.items():
        if not res:
            continue
        col = {k: np.array([getattr(x, k) for x in res]) for k in _SCALARS}
        opened = [x for x in res if x.open_hand]
        centre = np.concatenate([x.tips_centre for x in opened] or [np.zeros(0)])
        apex = np.concatenate([x.tips_apex for x in opened] or [np.zeros(0)])
        paired = 100.0 * np.isfinite(centre).sum() / (5 * len(opened)) if opened else np.nan
        good = 100.0 * float(np.mean(np.nan_to_num(col["gated_on"]) >= 0.9))
        lines.append(
            f"{model:>22} {len(res):>4} {100 * det['found'].mean():5.1f} "
            f"{np.median(det['ms']):6.1f} {100 * det['hint_found'].mean():5.1f} "
            f"{np.median(det['hint_ms']):7.1f} {100 * np.nanmean(col['skin_frac']):5.1f} "
            f"{100 * np.nanmean(col['img_on']):7.1f} {100 * np.nanmean(col['ungated_on']):11.1f} "
            f"{100 * np.nanmean(col['gated_on']):9.1f} {good:5.1f} "
            f"{_q(centre, 50):5.1f} {_q(centre, 90):5.1f} "
            f"{_q(apex, 50):6.1f} {paired:5.1f} {np.nanmean(col['precision']):5.3f} "
            f"{np.nanmean(col['recall']):5.3f} {np.nanmedian(col['ms_ungated']):10.1f} "
            f"{np.nanmedian(col['ms_gated']):8.1f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", type=Path, default=VIDEO)
    ap.add_argument(
        "--stride", type=int, default=3, help="measure every n-th frame (odd: both splits)"
    )
    ap.add_argument("--max-frames", type=int, default=0, help="at most this many (0: all)")
    ap.add_argument("--skin", type=Path, action="append", default=[], help="more skin models")
    ap.add_argument("--split", default="even", choices=SPLITS, help="the skin training split")
    ap.add_argument("--margin", type=float, default=HandRegionConfig().margin)
    ap.add_argument("--wrist-offset", type=float, default=HandRegionConfig().wrist_offset)
    args = ap.parse_args(argv)
    if not args.video.is_file():
        print(f"no video at {args.video}", file=sys.stderr)
        return 2
    if args.stride < 1:
        print(f"--stride must be >= 1, got {args.stride}", file=sys.stderr)
        return 2
    region = HandRegionConfig(margin=args.margin, wrist_offset=args.wrist_offset)
    detector = make_detector("mediapipe")
    assert detector is not None
    models = {"shipped (default)": SkinModel.default()}
    models.update({p.name: SkinModel.load(p) for p in args.skin})
    # each measured frame and the one before it (whose detection gates it)
    wanted = [
        (i, img)
        for i, img in read_frames(args.video, None)
        if i % args.stride == 0 or (i + 1) % args.stride == 0
    ]
    frames = [(i, img) for i, img in wanted if i % args.stride == 0]
    if args.max_frames:
        frames = frames[: args.max_frames]
        wanted = [(i, img) for i, img in wanted if i <= frames[-1][0]]
    n_total = frames[-1][0] + 1 if frames else 0
    train, held = split_frames(max(n_total, 2), args.split)
    kps: dict[int, np.ndarray] = {}
    det: dict[str, list[float]] = {"found": [], "ms": [], "hint_found": [], "hint_ms": []}
    hint: Detection | None = None
    measured = {i for i, _ in frames}
    for i, img in wanted:
        if i not in measured:  # the frame before a measured one: its gate only
            found = detector.detect(img)
            if found:
                kps[i] = np.asarray(found[0].keypoints)
            continue
        t0 = time.perf_counter()
        found = detector.detect(img)
        det["ms"].append((time.perf_counter() - t0) * 1e3)
        det["found"].append(bool(found))
        t0 = time.perf_counter()
        tracked = detector.detect(img, hint)
        det["hint_ms"].append((time.perf_counter() - t0) * 1e3)
        det["hint_found"].append(bool(tracked))
        hint = tracked[0] if tracked else None
        if found:
            kps[i] = np.asarray(found[0].keypoints)
    results: dict[str, dict[int, FrameResult]] = {m: {} for m in models}
    for i, img in frames:
        kp = kps.get(i)
        if kp is None:
            continue
        prev = kps.get(i - 1, kp)  # the first frame: its own detection
        for name, model in models.items():
            results[name][i] = measure(img, kp, prev, model, i, region)
    idx = np.array([i for i, _ in frames])
    open_idx = {i for i in measured if i in kps and is_open_hand(kps[i])}
    sets = {
        f"all frames (stride {args.stride})": set(idx.tolist()),
        f"skin training frames ({args.split} split)": set(train.tolist()) & set(idx.tolist()),
        "held-out frames": set(held.tolist()) & set(idx.tolist()),
        "open-hand frames": open_idx,
    }
    print(
        f"video {args.video}: {len(frames)} frames, {len(open_idx)} open-hand; gate: hull "
        f"+ {region.margin} finger widths, wrist cut {region.wrist_offset} palm lengths out"
    )
    for name, members in sets.items():
        sel = np.array([i in members for i in idx])
        det_sel = {k: np.array(v)[sel] for k, v in det.items()}
        if not sel.any():
            continue
        rows = {m: [r[i] for i in sorted(members) if i in r] for m, r in results.items()}
        print(table(name, rows, det_sel))
    print(
        "\nunits: det/hint: detector hands found [%] and ms per image (whole image / crop "
        "around the previous frame's hand); on% shares of a mask on the hand; tip50/tip90/"
        "apex50 [px] on open-hand frames; P/R whole-image skin precision/recall against the "
        "detector's labels; ms per image (median)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
