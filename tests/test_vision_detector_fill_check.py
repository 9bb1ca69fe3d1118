"""On a frame without an accepted fit, a detection far from the rejected fit fills nothing
(`FusionConfig.fill_fit_gate`), nor, where asked, a detected tip whose two views disagree
(`FusionConfig.fill_epipolar_px`); `handbridge.vision.detector.fill_check`."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES, HandModel
from handbridge.stereo import default_rig
from handbridge.vision.detector import detection_from_keypoints, pair_detections
from handbridge.vision.detector.fill_check import (
    agrees_with_fit,
    consistent_tips,
    rejected_keypoints,
    tip_epipolar,
)
from handbridge.vision.detector.fusion import DetectorFusion, FusionConfig

TIPS = list(TIP_INDICES)


class _NoDetector:
    name = "none"

    def detect(self, image, hint=None, search=True, fallback=None):  # type: ignore[no-untyped-def]
        return []

    def close(self) -> None:
        pass


def _hand(seed: int = 3) -> tuple[HandModel, np.ndarray]:
    """A random right-hand pose 0.5 m in front of the rig, palm to the cameras."""
    model = HandModel.default(side="right", hand_length=0.18)
    pose = model.random_pose(np.random.default_rng(seed))
    w = np.eye(4)
    w[:3, :3] = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]).T
    w[:3, 3] = (0.0, 0.0, 0.5)
    return model, model.forward(pose.with_wrist_pose(w))


def _detection(kp: np.ndarray, right_shift: dict[int, tuple[float, float]]):  # type: ignore[no-untyped-def]
    """The hand's two views, some of its right keypoints moved by (du, dv) [px]."""
    uv_l, uv_r = default_rig().project(kp)
    uv_r = uv_r.copy()
    for j, shift in right_shift.items():
        uv_r[j] += shift
    det = pair_detections(
        default_rig(),
        [detection_from_keypoints(uv_l, "right")],
        [detection_from_keypoints(uv_r, "right")],
    ).detection
    assert det is not None
    return det


def test_a_tip_off_its_epipolar_line_is_not_consistent() -> None:
    _, kp = _hand()
    rig = default_rig()
    # the right view's index tip on another point, 20 px across the epipolar lines
    det = _detection(kp, {TIPS[1]: (0.0, 20.0)})
    epi = tip_epipolar(rig, det)
    assert epi[1] > 15 and (np.delete(epi, 1) < 0.5).all()
    assert consistent_tips(rig, det, 5.0).tolist() == [True, False, True, True, True]
    assert consistent_tips(rig, det, 0.0).all()  # off


def test_a_fit_rejected_frame_withholds_a_detected_tip_the_views_disagree_on() -> None:
    model, kp = _hand()
    rig = default_rig()
    det = _detection(kp, {TIPS[1]: (0.0, 20.0), TIPS[3]: (3.0, 2.0)})
    seen = np.array([True, False, False, False, False])
    tips = np.where(seen[:, None], kp[TIPS], np.nan)
    src = ("contour", "predicted", "predicted", "predicted", "none")
    fusion = DetectorFusion(
        rig, _NoDetector(), model, FusionConfig(fill_epipolar_px=5.0, tip_offset=None)
    )
    res = fusion.resolve(det, tips, seen, np.array([1.0, 0.2, 0.2, 0.2, 0.0]), src, None)
    # the index tip, triangulated from two different points, is withheld; the ring tip,
    # 2 px off its line, is within the detector's noise and filled
    assert res.source == ("contour", "predicted", "detector", "detector", "detector")
    assert np.isnan(res.tips[1]).all()
    np.testing.assert_allclose(res.tips[2], kp[12], atol=1e-6)
    # off (the default): the old fill
    res = DetectorFusion(rig, _NoDetector(), model).resolve(det, tips, seen, np.zeros(5), src, None)
    assert res.source[1] == "detector"
    # an accepted fit that agrees with the detection keeps deciding (its value is reported)
    res = fusion.resolve(det, tips, seen, np.zeros(5), src, kp[TIPS])
    assert res.source[1] == "detector"
    np.testing.assert_allclose(res.tips[1], kp[8])


class _Fit:
    def __init__(self, keypoints: np.ndarray, accepted: bool = False) -> None:
        self.keypoints = keypoints
        self.accepted = accepted


class _Driver:
    def __init__(self, fit: _Fit | None) -> None:
        self.last_fit = None if fit is None else ((None, None), fit, np.zeros((0, 3)))


def test_a_detection_far_from_the_rejected_fit_fills_nothing() -> None:
    model, kp = _hand()
    rig = default_rig()
    det = _detection(kp, {})
    assert agrees_with_fit(det, kp + 0.02, 0.04)  # a rejected fit 35 mm off: near
    assert not agrees_with_fit(det, kp + 0.03, 0.04)  # 52 mm: another hand
    assert agrees_with_fit(det, None, 0.04) and agrees_with_fit(det, kp + 0.1, 0.0)
    seen = np.zeros(5, bool)
    tips = np.full((5, 3), np.nan)
    src = ("predicted",) * 5
    fusion = DetectorFusion(rig, _NoDetector(), model)
    # the rejected fit 87 mm from the detection (a wrong detection): no fill
    far = rejected_keypoints(_Driver(_Fit(kp + 0.05)))
    assert far is not None
    res = fusion.resolve(det, tips, seen, np.zeros(5), src, None, None, None, far)
    assert res.source == src
    # 17 mm: the detection's tips fill
    near = rejected_keypoints(_Driver(_Fit(kp + 0.01)))
    res = fusion.resolve(det, tips, seen, np.zeros(5), src, None, None, None, near)
    assert res.source == ("detector",) * 5
    off = DetectorFusion(rig, _NoDetector(), model, FusionConfig(fill_fit_gate=0.0))
    res = off.resolve(det, tips, seen, np.zeros(5), src, None, None, None, far)
    assert res.source == ("detector",) * 5
    # an accepted fit is no rejected one (its own gate, ``fill_gate``, decides); no fit
    assert rejected_keypoints(_Driver(_Fit(kp + 0.05, accepted=True))) is None
    assert rejected_keypoints(_Driver(None)) is None and rejected_keypoints(None) is None


@pytest.mark.parametrize("name", ["fill_epipolar_px", "fill_fit_gate", "fill_place_px"])
def test_fill_checks_must_not_be_negative(name: str) -> None:
    with pytest.raises(ConfigError, match=name):
        FusionConfig(**{name: -1.0})


def test_a_tip_the_views_disagree_on_fills_on_the_agreeing_view_at_the_fit_depth() -> None:
    from handbridge.vision.detector.fill_value import on_fit_depth

    model, kp = _hand()
    rig = default_rig()
    # the right view put the index tip 12 px along its epipolar line and 20 px across it:
    # triangulated, the two points land far off in depth
    det = _detection(kp, {TIPS[1]: (12.0, 20.0)})
    assert np.linalg.norm(det.keypoints[8] - kp[8]) > 0.02
    # the rejected fit: near the hand, its index tip 6 mm deeper than the drawn one
    rejected = kp.copy()
    rejected[8, 2] += 0.006
    seen = np.array([True, False, False, False, False])
    tips = np.where(seen[:, None], kp[TIPS], np.nan)
    src = ("contour", "predicted", "predicted", "predicted", "none")
    # the detector's values as they are (`tip_offset` moves them along the fingers)
    fusion = DetectorFusion(rig, _NoDetector(), model, FusionConfig(tip_offset=None))
    res = fusion.resolve(det, tips, seen, np.zeros(5), src, None, None, None, rejected)
    # still reported, from the left view (the one that agrees with the fit), on its ray
    # at the fit's depth: off only by that depth
    assert res.source == ("contour", "detector", "detector", "detector", "detector")
    assert abs(res.tips[1][2] - rejected[8, 2]) < 1e-9
    np.testing.assert_allclose(
        rig.project(res.tips[1][None])[0][0], det.left.keypoints[8], atol=1e-6
    )
    assert np.linalg.norm(res.tips[1] - kp[8]) < 0.0075
    # the consistent tips are the triangulated ones, untouched
    np.testing.assert_allclose(res.tips[2:], det.keypoints[[12, 16, 20]], atol=1e-9)
    # off, or without a rejected fit: the triangulated value
    moved, placed = on_fit_depth(rig, det, rejected, 0.0)
    assert not placed.any() and np.allclose(moved, det.keypoints[TIPS])
    moved, placed = on_fit_depth(rig, det, None, 5.0)
    assert not placed.any()
    off = DetectorFusion(
        rig, _NoDetector(), model, FusionConfig(fill_place_px=0.0, tip_offset=None)
    )
    res = off.resolve(det, tips, seen, np.zeros(5), src, None, None, None, rejected)
    np.testing.assert_allclose(res.tips[1], det.keypoints[8])
