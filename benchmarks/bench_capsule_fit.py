"""Where the silhouette fit settles on the capsule hand when it starts at the truth.

The capsule hand (`capsule_hand`, a benchmark input) differs from our model in its palm
(the bare keypoint outline; ours has a rim) and its wrist (skin above a sleeve), and the
fit is rejected on every one of its frames. This measures what a different loss or
acceptance could at best recover: on each frame the fit starts at the IK of the drawn
keypoints (the truth) and runs as a warm fit (`SilhouetteFitter.fit`) on the silhouettes
the fused tracker prepared for that frame. Per case it prints, for three hand models
(``ours``: the model the tracker tracks with, at the length it has measured; ``ours@L``:
ours at the drawn length; ``bones``: ours fitted to the drawn bones and palm, as
``bench_vs_mediapipe --oracle-bones``) and each fit variant (``plain`` least squares,
``cauchy`` with ``loss_scale_px = --loss-scale``, each also ``-nopalm``: the contour
points nearest the palm at the start left out), the fitted tips' error [mm] over the
visible tips (median, p90, per finger median, thumb first) and the fit's median rms
[px]; ``ik`` is the start itself (the model's floor), its last column how many of those
tips' fingers the IK left at a joint limit (the drawn pose outside the model's range).

Cases are capsule frames other than bench_vs_mediapipe's (its capsule-real-R19-clutter is
frames 0-145, stride 5, seed 7): start, stride, drawn hand length [m], scene seed.

    python -m benchmarks.bench_capsule_fit [--cases s300,s160,s450] [--frames 12]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

# name -> (first frame, stride, hand length [m], scene seed, time offset [s])
CASES: dict[str, tuple[int, int, float, int, float]] = {
    "s300": (300, 5, 0.19, 21, 3.0),
    "s160": (160, 6, 0.17, 22, 7.0),
    "s450": (450, 5, 0.21, 23, 11.0),
}


def _frames(case: str, n: int, rig: Any) -> list[tuple[Any, Any]]:
    from capsule_hand import CapsuleHandSource, wrist_path

    start, stride, length, seed, t0 = CASES[case]
    src = CapsuleHandSource(
        rig, frames=10**4, stride=1, background="clutter", hand_length=length, seed=seed
    )
    src.kp_hand = src.kp_hand[start::stride][:n]
    src.times = np.arange(len(src.kp_hand)) / 15.0 + t0
    src.hand_to_left = wrist_path(src.times)
    return list(src)


def _without_palm(fitter: Any, keypoints: np.ndarray, views: Any) -> Any:
    """The views without the contour points nearest the palm of the hand at
    ``keypoints`` (21, 3) [m] (primitives 15.. are the palm's)."""
    out = []
    for k, v in enumerate(views):
        prim, _ = fitter.nearest_primitives(keypoints, v.contour, k)
        out.append(v._replace(contour=np.ascontiguousarray(v.contour[prim < 15])))
    return tuple(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--loss-scale", type=float, default=0.5)
    args = ap.parse_args()
    cases = args.cases.split(",")
    bad = [c for c in cases if c not in CASES]
    if bad:
        raise SystemExit(f"unknown case(s) {bad}; valid: {sorted(CASES)}")

    import cv2

    cv2.setNumThreads(1)
    import capsule_hand

    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from handbridge.hand import HandModel
    from handbridge.hand.joints import TIP_INDICES
    from handbridge.stereo import default_rig
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.detector import make_detector
    from handbridge.vision.detector.mediapipe import MediaPipeConfig
    from handbridge.vision.model_fit import SilhouetteFitter

    tips = list(TIP_INDICES)
    rig = default_rig()
    det = make_detector("mediapipe", MediaPipeConfig(track_model="full", search_model="full"))
    for case in cases:
        length = CASES[case][2]
        tracker = HandTracker(rig, TrackerConfig(side="right"), detector=det)
        models = {
            "ours": tracker.model,
            "ours@L": HandModel.default(hand_length=length),
            "bones": HandModel.default(hand_length=length).fit(
                capsule_hand.hand_keypoints(length), "segments"
            ),
        }
        base = tracker.config.fit
        fitters = {
            (name, loss): SilhouetteFitter(
                rig, model, dataclasses.replace(base, loss_scale_px=loss)
            )
            for name, model in models.items()
            for loss in (0.0, args.loss_scale)
        }
        errs: dict[tuple[str, str], list[np.ndarray]] = {}
        rms: dict[tuple[str, str], list[float]] = {}
        clamped: dict[str, int] = {}
        for frame, truth in _frames(case, args.frames, rig):
            tracker.observe(frame)
            # the silhouettes this frame's fit explained (the fit driver's diagnostics)
            last = tracker._fit.last_fit if tracker._fit is not None else None
            if last is None:
                continue
            views = last[0]
            vis = truth.visible_left[tips] & truth.visible_right[tips]
            drawn = truth.keypoints_left
            for (name, loss), fitter in fitters.items():
                start = fitter.model.inverse_keypoints(drawn)
                kp0 = fitter.model.forward(start)
                e0 = np.where(vis, np.linalg.norm(kp0[tips] - drawn[tips], axis=1), np.nan)
                if loss == 0.0:
                    errs.setdefault((name, "ik"), []).append(e0)
                    clamped[name] = clamped.get(name, 0) + int((start.clamped & vis).sum())
                for palm in (True, False):
                    vv = views if palm else _without_palm(fitter, kp0, views)
                    fit = fitter.fit(vv, start, warm=True, prior=start)
                    e = np.linalg.norm(fit.keypoints[tips] - drawn[tips], axis=1)
                    key = (name, ("cauchy" if loss else "plain") + ("" if palm else "-nopalm"))
                    errs.setdefault(key, []).append(np.where(vis, e, np.nan))
                    rms.setdefault(key, []).append(float(fit.rms_px))
        print(f"\n{case} (start, stride, length, seed: {CASES[case][:4]}), tracked at "
              f"{tracker.model.hand_length:.3f} m")  # fmt: skip
        print("  model   variant         tips  median    p90   per finger median   rms, ik: limit")
        for key, rows in errs.items():
            e = np.array(rows) * 1e3  # (frames, 5) [mm], NaN where not visible
            flat = e[np.isfinite(e)]
            fingers = " ".join(f"{np.nanmedian(c):4.1f}" for c in e.T)
            r = f"{np.median(rms[key]):5.2f}" if key in rms else f"{clamped[key[0]]:5d}"
            print(
                f"  {key[0]:7s} {key[1]:14s} {len(flat):5d} {np.median(flat):7.2f} "
                f"{np.percentile(flat, 90):6.2f}   {fingers}   {r}"
            )


if __name__ == "__main__":
    main()
