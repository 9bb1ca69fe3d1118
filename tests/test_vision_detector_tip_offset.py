"""The detector's tips lie short of the most distal point along their fingers: on a frame
without an accepted fit, a filled tip is moved by the offset learned from the contour's
tips (`FusionConfig.tip_offset`, `handbridge.vision.detector.tip_offset`)."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES
from handbridge.stereo import default_rig
from handbridge.vision.detector import detection_from_keypoints, pair_detections
from handbridge.vision.detector.fusion import DetectorFusion, FusionConfig
from handbridge.vision.detector.tip_offset import TipOffset, TipOffsetConfig, finger_axes
from tests.test_vision_detector_fill_check import _hand, _NoDetector

TIPS = np.array(TIP_INDICES)
SHORT = np.array([0.009, 0.004, 0.007, 0.0075, 0.005])  # [m] per finger, thumb first


def _short_detection(kp: np.ndarray, short: np.ndarray = SHORT):  # type: ignore[no-untyped-def]
    """Both views' detections of the hand with each tip ``short`` [m] back along its
    distal segment (as MediaPipe places its tip landmark)."""
    rig = default_rig()
    moved = kp.copy()
    seg = kp[TIPS] - kp[TIPS - 1]
    moved[TIPS] -= short[:, None] * seg / np.linalg.norm(seg, axis=1, keepdims=True)
    uv_l, uv_r = rig.project(moved)
    det = pair_detections(
        rig, [detection_from_keypoints(uv_l, "right")], [detection_from_keypoints(uv_r, "right")]
    ).detection
    assert det is not None
    return det


def test_the_offsets_are_learned_from_the_contour_tips() -> None:
    _, kp = _hand()
    det = _short_detection(kp)
    offset = TipOffset(TipOffsetConfig(prior_weight=0))
    # the contour measures the true (most distal) tips but the little finger's; the ring
    # finger's contour tip is another finger's (25 mm across its line): no sample
    tips = kp[TIPS].copy()
    tips[3] += np.array([0.025, 0.0, 0.0])
    measured = np.array([True, True, True, True, False])
    took = offset.learn(det, tips, measured)
    assert took.tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(offset.offsets()[:3], SHORT[:3], atol=2e-4)
    # without a sample a finger keeps its prior
    assert offset.offsets()[3:].tolist() == list(TipOffsetConfig().prior[3:])
    assert offset.samples() == [1, 1, 1, 0, 0]


def test_the_prior_counts_as_samples_and_the_offset_stays_within_bounds() -> None:
    _, kp = _hand()
    det = _short_detection(kp)
    prior = (0.01, 0.01, 0.01, 0.01, 0.01)
    offset = TipOffset(TipOffsetConfig(prior=prior, prior_weight=2))
    np.testing.assert_allclose(offset.offsets(), prior)
    for _ in range(3):  # three samples outweigh the prior's two
        offset.learn(det, kp[TIPS], np.ones(5, bool))
    np.testing.assert_allclose(offset.offsets(), SHORT, atol=2e-4)
    # a contour tip 30 mm beyond the detected one (outside the bounds) is no sample
    far = kp[TIPS] + 0.03 * finger_axes(det)
    assert not TipOffset().learn(det, far, np.ones(5, bool)).any()
    clipped = TipOffset(TipOffsetConfig(prior=(0.05,) * 5, bounds=(0.0, 0.02)))
    assert clipped.offsets().tolist() == [0.02] * 5


def test_a_shifted_detection_moves_its_tips_in_3d_and_in_both_views() -> None:
    _, kp = _hand()
    rig = default_rig()
    det = _short_detection(kp)
    offset = TipOffset(TipOffsetConfig(prior=tuple(SHORT), prior_weight=1))
    moved = offset.shifted(rig, det)
    # the tips are back at the distal points (the distal segment's direction is the
    # drawn one: the tips moved along it); the other keypoints untouched
    np.testing.assert_allclose(moved.keypoints[TIPS], kp[TIPS], atol=1e-6)
    others = np.delete(np.arange(21), TIPS)
    np.testing.assert_array_equal(moved.keypoints[others], det.keypoints[others])
    uv_l, uv_r = rig.project(kp[TIPS])
    np.testing.assert_allclose(moved.left.keypoints[TIPS], uv_l, atol=1e-6)
    np.testing.assert_allclose(moved.right.keypoints[TIPS], uv_r, atol=1e-6)


def test_a_fit_rejected_frame_fills_at_the_most_distal_point() -> None:
    model, kp = _hand()
    rig = default_rig()
    det = _short_detection(kp)
    fusion = DetectorFusion(rig, _NoDetector(), model)
    # the contour measures the thumb, index and middle tips for a few frames, without a fit
    seen = np.array([True, True, True, False, False])
    src = ("contour", "contour", "contour", "predicted", "predicted")
    tips = np.where(seen[:, None], kp[TIPS], np.nan)
    for _ in range(8):
        res = fusion.resolve(det, tips, seen, np.ones(5), src, None)
    assert res.source == ("contour",) * 3 + ("detector",) * 2
    # the ring and little tips (prior and learned alike: 7.5 and 5 mm short) are filled
    # within 1.5 mm of the distal points; the detector's own values are 5-7.5 mm short
    assert (np.linalg.norm(det.keypoints[[16, 20]] - kp[[16, 20]], axis=1) > 0.0045).all()
    assert (np.linalg.norm(res.tips[3:] - kp[[16, 20]], axis=1) < 0.0015).all()
    # the learned offsets: the contour's fingers' own
    assert fusion.offset is not None
    np.testing.assert_allclose(fusion.offset.offsets()[:3], SHORT[:3], atol=2e-4)
    # off: the detector's values
    off = DetectorFusion(rig, _NoDetector(), model, FusionConfig(tip_offset=None))
    res = off.resolve(det, tips, seen, np.ones(5), src, None)
    np.testing.assert_allclose(res.tips[3:], det.keypoints[[16, 20]])
    # an accepted fit decides its tips (its values are reported, unmoved)
    res = fusion.resolve(det, tips, seen, np.ones(5), src, kp[TIPS])
    np.testing.assert_allclose(res.tips[3:], kp[[16, 20]])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("prior", (0.01, 0.01)),
        ("prior", (0.01, 0.01, np.nan, 0.01, 0.01)),
        ("prior_weight", -1),
        ("window", 0),
        ("max_across", -0.001),
        ("bounds", (0.02, 0.0)),
    ],
)
def test_bad_tip_offset_config_is_refused(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"TipOffsetConfig.{field}"):
        TipOffsetConfig(**{field: value})  # type: ignore[arg-type]
