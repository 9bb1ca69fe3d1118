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

``--palm-search`` measures instead whether the silhouettes tell the drawn hand's finger
proportions: our model with its finger bases (the palm) scaled by ``p`` and its fingers by
the factor that keeps the hand length (the drawn one), for each ``p`` of ``--palm-grid``
(the drawn hand's own ``p``, its middle MCP distance over ours, is printed; 1 is our
model). Per case and reading it prints the median over frames of each frame's least-rms
``p`` and the median rms per ``p``. Readings: ``drawn``, one iteration (least squares) from
the IK of the drawn pose, the cost at the truth; ``tracked``, two warm fits in turn from
the tracker's fit of the frame, as an online estimate such as
`handbridge.vision.hand_shape`'s would read it (``plain``, ``cauchy`` with
``--loss-scale``; ``plain+tips``: also anchored at the drawn tips, ``tip_sigma`` 2 mm).

Cases are capsule frames other than bench_vs_mediapipe's (its capsule-real-R19-clutter is
frames 0-145, stride 5, seed 7): start, stride, drawn hand length [m], scene seed.

    python -m benchmarks.bench_capsule_fit [--cases s300,s160,s450] [--frames 12]
    python -m benchmarks.bench_capsule_fit --palm-search [--palm-grid 0.95,1.0,...]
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


def _palm_models(length: float, grid: list[float]) -> list[Any]:
    """Our right-hand model of ``length`` [m] with its finger bases scaled by each ``p`` of
    ``grid`` and its finger links by the factor that keeps the hand length."""
    from handbridge.hand import HandModel, anthropometry

    bases, links = anthropometry.base_positions(length), anthropometry.segment_lengths(length)
    mcp, finger = float(np.linalg.norm(bases[2])), float(links[2].sum())
    return [
        HandModel.build(link_lengths=links * ((length - p * mcp) / finger),
                        base_positions=bases * p, hand_length=length)
        for p in grid
    ]  # fmt: skip


def _palm_search(
    case: str, frames: list[Any], tracker: Any, grid: list[float], loss: float
) -> None:
    """Print the ``--palm-search`` readings of ``case`` (see the module docstring)."""
    import capsule_hand

    from handbridge.hand import HandModel, anthropometry
    from handbridge.hand.joints import TIP_INDICES
    from handbridge.vision.model_fit import SilhouetteFitter

    length = CASES[case][2]
    drawn_model = HandModel.default(hand_length=length).fit(
        capsule_hand.hand_keypoints(length), "segments"
    )
    drawn_p = np.linalg.norm(drawn_model.right_base_positions[2]) / np.linalg.norm(
        anthropometry.base_positions(length)[2]
    )
    base = dataclasses.replace(tracker.config.fit, restart_rms_px=np.inf, search_rms_px=np.inf)
    readings = {
        "drawn": dataclasses.replace(base, max_nfev=1),
        "tracked plain": base,
        "tracked cauchy": dataclasses.replace(base, loss_scale_px=loss),
        "tracked plain+tips": dataclasses.replace(base, tip_sigma=0.002),
    }
    models = _palm_models(length, grid)
    fitters = {
        name: [SilhouetteFitter(tracker.rig, m, cfg) for m in models]
        for name, cfg in readings.items()
    }
    tips = list(TIP_INDICES)
    rms: dict[str, list[list[float]]] = {name: [] for name in readings}
    for frame, truth in frames:
        tracker.observe(frame)
        last = tracker._fit.last_fit if tracker._fit is not None else None
        if last is None:
            continue
        views, fit = last[0], last[1]
        for name, row in fitters.items():
            out = []
            for fitter in row:
                if name == "drawn":
                    start = fitter.model.inverse_keypoints(truth.keypoints_left)
                    r = fitter.fit(views, start, warm=True, prior=start)
                else:
                    anchor = {}
                    if name.endswith("+tips"):
                        anchor = {"tips": truth.keypoints_left[tips], "tips_seen": np.ones(5, bool)}
                    pose = fit.pose
                    for _ in range(2):
                        r = fitter.fit(views, pose, warm=True, **anchor)
                        pose = r.pose
                out.append(float(r.rms_px) if np.isfinite(r.rms_px) else np.inf)
            rms[name].append(out)
    print(f"\n{case} palm search (drawn p {drawn_p:.3f}, length {length} m)")
    print("  reading             frames  median best p   median rms per p: " + " ".join(
        f"{p:5.2f}" for p in grid))  # fmt: skip
    for name, rows in rms.items():
        a = np.array(rows)
        if not len(a):
            continue
        best = np.array(grid)[np.argmin(a, axis=1)]
        print(f"  {name:19s} {len(a):6d} {np.median(best):15.3f}   {'':17s} "
              + " ".join(f"{v:5.2f}" for v in np.median(a, axis=0)))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--loss-scale", type=float, default=0.5)
    ap.add_argument(
        "--palm-search",
        action="store_true",
        help="measure the least-rms palm/finger split instead (see the docstring)",
    )
    ap.add_argument("--palm-grid", default="0.95,1.0,1.05,1.1,1.15,1.2,1.25")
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
        if args.palm_search:
            grid = [float(p) for p in args.palm_grid.split(",")]
            _palm_search(case, _frames(case, args.frames, rig), tracker, grid, args.loss_scale)
            continue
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
