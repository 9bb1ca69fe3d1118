"""How well the detector's triangulated landmarks measure a hand's bone lengths.

MediaPipe Hands (the fused tracker's detector, `make_detector("mediapipe")`) runs on
each camera with crop tracking from the last frame; its 21 landmarks are paired and
triangulated (`pair_detections`), and every bone whose two keypoints are valid (both
views confident) gives a length per frame. Per sequence it prints, per finger (thumb
first) and bone (wrist-to-base, then the three links), the median over the frames of
the measured length over the drawn one, and the same for the drawn hand over our model
at the drawn hand's length (``drawn/ours``: what a proportions estimate has to find).

The renders of handbridge are drawn with our own model, so their ratios are the
detector's own bias (where it puts a joint on a hand without creases). For the capsule
hand (`capsule_hand`, a benchmark input) the last table divides its readings by the mean
bias of the rendered sequences (``corrected/drawn``: 1.0 where a bias-corrected reading
would recover the drawn bone). Frames: ``--frames`` from the start of each sequence, the
capsule hand from ``--capsule-start`` with ``--capsule-stride`` (not bench_vs_mediapipe's
frames, 0-145, stride 5).

    python -m benchmarks.bench_detector_bones [--frames 40]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

# name -> (sequence, side, hand length [m], seed): seeds outside bench_vs_mediapipe's
RENDERS: dict[str, tuple[str, str, float, int]] = {
    "waving-R18": ("waving", "right", 0.18, 4242),
    "rotating-L20": ("rotating", "left", 0.20, 4243),
    "random-R16": ("random", "right", 0.16, 4244),
}
ROWS = ("base", "proximal", "middle", "distal")


def _bones(kp: np.ndarray) -> np.ndarray:
    from handbridge.hand.joints import BONES

    b = np.array(BONES)
    return np.asarray(np.linalg.norm(kp[..., b[:, 1], :] - kp[..., b[:, 0], :], axis=-1))


def _measure(frames: list[tuple[Any, Any]], side: str, rig: Any, det: Any) -> np.ndarray:
    """(F, 20) [m] the triangulated bones of every paired frame (NaN: not valid)."""
    from handbridge.hand.joints import BONES
    from handbridge.vision.detector import pair_detections

    b = np.array(BONES)
    last: list[Any] = [None, None]
    near = None
    out = []
    for frame, _ in frames:
        views = [det.detect(img, h) for img, h in zip((frame.left, frame.right), last, strict=True)]
        res = pair_detections(rig, views[0], views[1], near=near, side=side)  # type: ignore[arg-type]
        if res.detection is None:
            last = [v[0] if v else None for v in views]
            continue
        d = res.detection
        last, near = [d.left, d.right], d.wrist
        lengths = _bones(d.keypoints)
        lengths[~(d.valid[b[:, 0]] & d.valid[b[:, 1]])] = np.nan
        out.append(lengths)
    return np.array(out).reshape(-1, 20)


def _table(title: str, ratio: np.ndarray) -> None:
    print(f"  {title}")
    r = ratio.reshape(5, 4).T
    print("    " + " ".join(f"{f:>7}" for f in ("thumb", "index", "middle", "ring", "little")))
    for name, row in zip(ROWS, r, strict=True):
        print(f"    {name:>8} " + " ".join(f"{v:7.2f}" for v in row))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--capsule-start", type=int, default=300)
    ap.add_argument("--capsule-stride", type=int, default=7)
    args = ap.parse_args()
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    from capsule_hand import CapsuleHandSource, wrist_path

    from handbridge.hand import HandModel
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.stereo import default_rig
    from handbridge.vision.detector import make_detector

    rig = default_rig()
    det = make_detector("mediapipe")
    bias = []
    for name, (seq, side, length, seed) in RENDERS.items():
        cfg = SyntheticConfig(frames=args.frames, sequence=seq, side=side, hand_length=length,
                              background="clutter", seed=seed)  # fmt: skip
        with SyntheticSource(cfg, rig=rig) as src:
            frames = [(f.without_truth(), f.truth) for f in src]
        drawn = np.median(_bones(np.array([t.keypoints_left for _, t in frames])), axis=0)
        meas = _measure(frames, side, rig, det)
        ratio = np.nanmedian(meas, axis=0) / drawn
        bias.append(ratio)
        print(f"\n{name}: {len(meas)} of {len(frames)} frames paired")
        _table("measured/drawn (the detector's bias on our model)", ratio)
    length = 0.19
    src_c = CapsuleHandSource(rig, frames=10**4, stride=1, background="clutter", seed=21)
    src_c.kp_hand = src_c.kp_hand[args.capsule_start :: args.capsule_stride][: args.frames]
    src_c.times = np.arange(len(src_c.kp_hand)) / 15.0 + 3.0
    src_c.hand_to_left = wrist_path(src_c.times)
    frames = list(src_c)
    drawn = np.median(_bones(np.array([t.keypoints_left for _, t in frames])), axis=0)
    ours = HandModel.default(hand_length=length).bone_lengths
    meas = _measure(frames, "right", rig, det)
    reading = np.nanmedian(meas, axis=0)
    print(f"\ncapsule-R19: {len(meas)} of {len(frames)} frames paired")
    _table("drawn/ours (what an estimate must find)", drawn / ours)
    _table("measured/drawn", reading / drawn)
    corrected = reading / np.mean(bias, axis=0)
    _table("corrected/drawn (measured / the renders' mean bias)", corrected / drawn)


if __name__ == "__main__":
    main()
