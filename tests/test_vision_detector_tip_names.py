"""On a frame without an accepted fit, a contour tip the detection names as another
finger's moves to that finger (`handbridge.vision.detector.tip_names`,
`FusionConfig.rename_gap`)."""

from __future__ import annotations

import numpy as np
import pytest
from test_vision_detector_fill_check import _detection, _hand, _NoDetector

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES
from handbridge.stereo import default_rig
from handbridge.vision.detector.fusion import DetectorFusion, FusionConfig
from handbridge.vision.detector.tip_names import renamed

TIPS = list(TIP_INDICES)


def _scene():  # type: ignore[no-untyped-def]
    model, kp = _hand(seed=5)
    return model, kp, _detection(kp, {})


def test_a_contour_tip_named_as_the_wrong_finger_moves_to_the_detected_one() -> None:
    model, kp, det = _scene()
    rig = default_rig()
    tips = kp[TIPS].copy()
    # the contour named the ring tip "index" (its prediction had drifted) and saw
    # neither the real index nor the ring; the thumb it measured 6 mm off (its own)
    tips[1] = kp[16] + 0.001
    tips[0] = kp[4] + np.array([0.006, 0.0, 0.0])
    seen = np.array([True, True, True, False, True])
    src = ("contour", "contour", "contour", "predicted", "contour")
    assert np.linalg.norm(kp[16] - kp[8]) > 0.03
    out = renamed(rig, det, tips, seen, src, 0.015)
    assert out.seen.tolist() == [True, False, True, True, True]
    assert out.source == ("contour", "predicted", "contour", "contour", "contour")
    assert out.moved.tolist() == [0, 1, 2, 1, 4]
    np.testing.assert_allclose(out.tips[3], kp[16] + 0.001)
    np.testing.assert_allclose(out.tips[0], tips[0])
    # the fusion reports it: the ring tip measured, the index filled from the detection
    # (the detected value as it is: an exact detector has no offset, `tip_offset`)
    fusion = DetectorFusion(rig, _NoDetector(), model, FusionConfig(tip_offset=None))
    res = fusion.resolve(det, tips, seen, np.where(seen, 1.0, 0.2), src, None)
    assert res.seen.tolist() == [True, False, True, True, True]
    assert res.source == ("contour", "detector", "contour", "contour", "contour")
    np.testing.assert_allclose(res.tips[1], det.keypoints[8])
    np.testing.assert_allclose(res.tips[3], kp[16] + 0.001)
    assert res.confidence[3] == 1.0
    # with an accepted fit the fit arbitrates (names unchanged); off: unchanged
    res = fusion.resolve(det, tips, seen, np.where(seen, 1.0, 0.2), src, kp[TIPS])
    assert res.seen.tolist() == seen.tolist()
    off = DetectorFusion(rig, _NoDetector(), model, FusionConfig(rename_gap=0.0, tip_offset=None))
    res = off.resolve(det, tips, seen, np.where(seen, 1.0, 0.2), src, None)
    assert res.seen.tolist() == seen.tolist()
    np.testing.assert_allclose(res.tips[1], tips[1])


def test_a_finger_keeps_its_contour_tip_when_a_misnamed_one_claims_it() -> None:
    _, kp, det = _scene()
    tips = kp[TIPS].copy()
    tips[1] = kp[16] + 0.001  # "index" on the ring tip, but the ring has its own
    seen = np.ones(5, bool)
    out = renamed(default_rig(), det, tips, seen, ("contour",) * 5, 0.015)
    assert out.seen.tolist() == [True, False, True, True, True]
    np.testing.assert_allclose(out.tips[3], kp[16])


def test_the_rename_gap_must_not_be_negative() -> None:
    with pytest.raises(ConfigError, match="rename_gap"):
        FusionConfig(rename_gap=-0.01)
