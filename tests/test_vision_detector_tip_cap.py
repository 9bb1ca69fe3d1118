"""On a frame without an accepted fit, a detected tip whose cap forms the outline in both
views is measured on it (`FusionConfig.tip_cap`, `handbridge.vision.detector.tip_cap`):
circle fits in both views, their centres triangulated, one radius out along the finger."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.stereo import default_rig
from handbridge.vision.detector import detection_from_keypoints, pair_detections
from handbridge.vision.detector.fusion import DetectorFusion, FusionConfig
from handbridge.vision.detector.tip_cap import TipCapConfig, cap_tips, fit_cap
from tests.test_vision_detector_fill_check import _hand, _NoDetector

RADIUS = 0.008  # [m] the drawn fingertip's radius


def _finger_outline(kp: np.ndarray, view: int, shift: tuple[float, float] = (0.0, 0.0)):  # type: ignore[no-untyped-def]
    """(N, 2) [px] a closed outline of the index finger's distal part in one view: the
    tip sphere's projected circle over the top, the finger's sides 60 px down, 1 px apart
    (moved by ``shift`` [px])."""
    rig = default_rig()
    u = kp[8] - kp[7]
    u /= np.linalg.norm(u)
    centre3 = kp[8] - RADIUS * u
    c = rig.project(centre3[None])[view][0]
    z = centre3[2] if view == 0 else rig.to_right(centre3[None])[0, 2]
    r = RADIUS * rig.left.fx / z
    uv = rig.project(kp[[7, 8]])[view]
    a = (uv[1] - uv[0]) / np.linalg.norm(uv[1] - uv[0])
    n = np.array([-a[1], a[0]])
    side = np.linspace(0.0, 60.0, 61)[:, None]
    angles = np.linspace(0.0, np.pi, int(np.pi * r))[:, None]
    arc = c + r * (np.cos(angles) * -n + np.sin(angles) * a)  # from one side over the top
    right = c - r * n - side[::-1] * a  # up the first side
    left = c + r * n - side * a  # down the other
    bottom = c + r * n - 60.0 * a + np.linspace(0, -2 * r, int(2 * r))[:, None] * n
    pts = np.vstack([right, arc, left, bottom])
    # uniform spacing, 1 px
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, s[-1], 1.0)
    return np.column_stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])]) + shift


def _noisy_detection(kp: np.ndarray):  # type: ignore[no-untyped-def]
    """The hand's detections, its index finger's distal segment (DIP and tip, as the
    detector's errors go together) 1.5 px left in the left view and 1.5 px right in the
    right one (3 px of disparity: ~15 mm in depth)."""
    rig = default_rig()
    uv_l, uv_r = rig.project(kp)
    uv_l, uv_r = uv_l.copy(), uv_r.copy()
    uv_l[[7, 8]] += (-1.5, 0.0)
    uv_r[[7, 8]] += (1.5, 0.0)
    det = pair_detections(
        rig, [detection_from_keypoints(uv_l, "right")], [detection_from_keypoints(uv_r, "right")]
    ).detection
    assert det is not None
    return det


def test_a_tip_is_measured_on_its_cap_in_both_views() -> None:
    _, kp = _hand()
    rig = default_rig()
    det = _noisy_detection(kp)
    assert np.linalg.norm(det.keypoints[8] - kp[8]) > 0.01
    contours = (_finger_outline(kp, 0), _finger_outline(kp, 1))
    tips, measured = cap_tips(rig, det, contours, TipCapConfig())
    # only the index tip has an outline near it
    assert measured.tolist() == [False, True, False, False, False]
    assert np.linalg.norm(tips[1] - kp[8]) < 0.001
    # one view's circle alone: its centre, radius and apex
    cap = fit_cap(contours[0], det.left.keypoints[8], det.left.keypoints[8] - det.left.keypoints[7],
                  float(kp[8, 2]), rig.left.fx, TipCapConfig())  # fmt: skip
    assert cap is not None
    assert abs(cap.radius - RADIUS * rig.left.fx / kp[8, 2]) < 0.5


def test_a_cap_is_refused_off_the_epipolar_lines_or_far_from_the_detected_tip() -> None:
    _, kp = _hand()
    rig = default_rig()
    det = _noisy_detection(kp)
    # the right view's outline 5 px down: its circle's centre is off the left one's line
    contours = (_finger_outline(kp, 0), _finger_outline(kp, 1, (0.0, 5.0)))
    assert not cap_tips(rig, det, contours, TipCapConfig())[1].any()
    assert cap_tips(rig, det, contours, TipCapConfig(max_epipolar_px=6.0))[1][1]
    # the outline 15 px beside the detected tip: nothing within snap_px
    contours = (_finger_outline(kp, 0, (15.0, 0.0)), _finger_outline(kp, 1, (15.0, 0.0)))
    assert not cap_tips(rig, det, contours, TipCapConfig())[1].any()
    # a circle of a radius no fingertip has at that depth (a 2 mm one) is refused
    small = TipCapConfig(radius_guess=0.002, radius_range=(0.5, 2.0))
    contours = (_finger_outline(kp, 0), _finger_outline(kp, 1))
    assert not cap_tips(rig, det, contours, small)[1].any()
    assert not cap_tips(rig, det, (np.zeros((0, 2)), contours[1]), TipCapConfig())[1].any()


def test_a_fit_rejected_frame_fills_a_tip_from_its_cap() -> None:
    model, kp = _hand()
    rig = default_rig()
    det = _noisy_detection(kp)
    contours = (_finger_outline(kp, 0), _finger_outline(kp, 1))
    seen = np.array([True, False, True, True, True])
    tips = np.where(seen[:, None], kp[[4, 8, 12, 16, 20]], np.nan)
    src = ("contour", "predicted", "contour", "contour", "contour")
    exact = FusionConfig(tip_offset=None)  # the detection's tip is not short here
    fusion = DetectorFusion(rig, _NoDetector(), model, exact)
    res = fusion.resolve(det, tips, seen, np.ones(5), src, None, None, None, None, contours)
    assert res.source[1] == "detector"
    assert np.linalg.norm(res.tips[1] - kp[8]) < 0.001
    # off, or without the contours: the triangulated detection (~15 mm off)
    off = DetectorFusion(rig, _NoDetector(), model, FusionConfig(tip_offset=None, tip_cap=None))
    res = off.resolve(det, tips, seen, np.ones(5), src, None, None, None, None, contours)
    np.testing.assert_allclose(res.tips[1], det.keypoints[8])
    res = fusion.resolve(det, tips, seen, np.ones(5), src, None)
    np.testing.assert_allclose(res.tips[1], det.keypoints[8])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("snap_px", 0.0),
        ("radius_guess", -0.001),
        ("half_arc", 0.0),
        ("max_epipolar_px", 0.0),
        ("min_behind", -1.0),
        ("radius_range", (2.0, 0.5)),
        ("radius_range", (0.0, 2.0)),
    ],
)
def test_bad_tip_cap_config_is_refused(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"TipCapConfig.{field}"):
        TipCapConfig(**{field: value})  # type: ignore[arg-type]
