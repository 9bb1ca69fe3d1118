"""The skin and contour stage on a few frames of the real hand video, against the
MediaPipe detector: the hand is found, the gated hand mask lies on the hand, the 2D tips
agree with the detector's, and the shipped skin model holds on a frame it was not
trained on (odd frames are held out). The full figures: benchmarks/bench_real_images.py.
Skipped (saying why) without ``../shared/data`` or the detector."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import require_detector

from handbridge.vision import SkinModel, TrackerConfig
from handbridge.vision.detector import make_detector
from handbridge.vision.hand_labels import (
    is_open_hand,
    label_precision_recall,
    match_tips,
    on_hand,
    skin_labels,
)
from handbridge.vision.hand_region import hand_region
from handbridge.vision.skin import AdaptiveSkin
from handbridge.vision.skin_real import read_frames
from handbridge.vision.views import View, ViewProcessor

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "human_hand_video.mp4"
if not VIDEO.is_file():
    pytest.skip(f"optional resource missing: the real hand video {VIDEO}", allow_module_level=True)
require_detector()

FRAMES = (299, 300, 301)
"""An open hand (300), the frame before it (its gate) and a held-out (odd) frame."""


@pytest.fixture(scope="module")
def frames() -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Frame number -> (image, the detector's (21, 2) keypoints)."""
    det = make_detector("mediapipe")
    assert det is not None
    out = {}
    with det:
        for i, img in read_frames(VIDEO, FRAMES):
            found = det.detect(img)
            assert found, f"no hand detected in frame {i}"
            out[i] = (img, np.asarray(found[0].keypoints))
    return out


def _on(view: View, truth: np.ndarray) -> float:
    assert view.mask is not None
    x0, y0 = view.origin
    h, w = view.mask.shape
    return float((view.mask & truth[y0 : y0 + h, x0 : x0 + w]).sum() / view.mask.sum())


def _views(img: np.ndarray, kp_gate: np.ndarray, gated: bool) -> list[View]:
    cfg = TrackerConfig(adapt=False)
    width = hand_region(kp_gate).finger_width
    vp = ViewProcessor(cfg, AdaptiveSkin(SkinModel.default(), cfg.skin), 25.0 * width, 0.01)
    gate = hand_region(kp_gate) if gated else None
    blobs = vp.blobs(img, 1, gate)
    return [vp.region(img, b, 0.5, gate=gate) for b in (blobs[:1] if gated else blobs)]


def test_gated_mask_lies_on_the_hand_and_tips_agree(
    frames: dict[int, tuple[np.ndarray, np.ndarray]],
) -> None:
    img, kp = frames[300]
    truth = on_hand(kp).mask(img.shape[:2])
    (view,) = _views(img, frames[299][1], gated=True)  # gated by the previous frame
    assert _on(view, truth) >= 0.9
    ungated = [v for v in _views(img, kp, gated=False) if v.mask is not None]
    assert max(_on(v, truth) for v in ungated) < 0.9  # the forearm runs into the mask
    assert is_open_hand(kp)
    width = hand_region(kp).finger_width
    m = match_tips(kp, view.tips.centre, 1.5 * width)
    assert np.isfinite(m.distance).sum() >= 4
    assert np.nanmedian(m.distance) <= 8.0


def test_shipped_skin_model_on_a_held_out_real_frame(
    frames: dict[int, tuple[np.ndarray, np.ndarray]],
) -> None:
    img, kp = frames[301]
    p, r = label_precision_recall(SkinModel.default().segment(img), skin_labels(kp, img.shape[:2]))
    assert p >= 0.6 and r >= 0.95, (p, r)
