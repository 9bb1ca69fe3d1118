"""On a frame without an accepted fit, a filled tip near its own finger's triangulated
outline takes that outline's depth, keeping where the detector puts it in the image (or
where one view's cap puts it): `FusionConfig.outline_depth`,
`handbridge.vision.detector.outline_tip`."""

from __future__ import annotations

import numpy as np

from handbridge.stereo import default_rig
from handbridge.vision.detector import detection_from_keypoints, pair_detections
from handbridge.vision.detector.fusion import DetectorFusion, FusionConfig
from tests.test_vision_detector_fill_check import _hand, _NoDetector
from tests.test_vision_detector_tip_cap import _finger_outline

SEEN = np.array([True, False, True, True, True])
SRC = ("contour", "predicted", "contour", "contour", "contour")


def _case(back_px: float = 0.0):  # type: ignore[no-untyped-def]
    """A hand, its detection with the index's distal segment 1 px off in disparity (~4 mm
    in depth) and its tip ``back_px`` short along the finger in both views, and one
    outline point of the index: beside the tip (4 mm across the finger
    and the view, 1 mm back along it), at the tip's depth."""
    model, kp = _hand()
    rig = default_rig()
    uv_l, uv_r = (uv.copy() for uv in rig.project(kp))
    uv_r[[7, 8]] += (1.0, 0.0)
    for uv in (uv_l, uv_r):
        back = uv[7] - uv[8]
        uv[8] += back_px * back / np.linalg.norm(back)
    det = pair_detections(
        rig, [detection_from_keypoints(uv_l, "right")], [detection_from_keypoints(uv_r, "right")]
    ).detection
    assert det is not None
    u = kp[8] - kp[7]
    u /= np.linalg.norm(u)
    across = np.cross(u, kp[8] / np.linalg.norm(kp[8]))
    across /= np.linalg.norm(across)
    side = kp[8] + 0.004 * across - 0.001 * u
    side *= kp[8, 2] / side[2]  # at the tip's depth
    tips = np.where(SEEN[:, None], kp[[4, 8, 12, 16, 20]], np.nan)
    return model, kp, det, side[None], tips


def test_a_filled_tip_takes_its_outlines_depth_on_the_detected_ray() -> None:
    model, kp, det, outline, tips = _case()
    rig = default_rig()
    assert abs(det.keypoints[8, 2] - kp[8, 2]) > 0.003  # the detection's depth is off
    cfg = FusionConfig(tip_offset=None, tip_cap=None)
    res = DetectorFusion(rig, _NoDetector(), model, cfg).resolve(
        det, tips, SEEN, np.ones(5), SRC, None, outline
    )
    assert res.source[1] == "detector"
    assert abs(res.tips[1, 2] - kp[8, 2]) < 5e-4  # the outline's depth
    # where the detector puts it in the left view, not beside the finger
    np.testing.assert_allclose(
        rig.project(res.tips[1][None])[0][0], det.left.keypoints[8], atol=1e-6
    )
    assert np.linalg.norm(res.tips[1] - kp[8]) < 0.001
    # off: the outline point itself, 4 mm beside the tip
    old = FusionConfig(tip_offset=None, tip_cap=None, outline_depth=False)
    res = DetectorFusion(rig, _NoDetector(), model, old).resolve(
        det, tips, SEEN, np.ones(5), SRC, None, outline
    )
    np.testing.assert_allclose(res.tips[1], outline[0])


def test_a_cap_in_one_view_places_the_tip_at_the_outlines_depth() -> None:
    # the detected tip 3 px short in both views: the cap says where the tip ends
    model, kp, det, outline, tips = _case(3.0)
    rig = default_rig()
    # the left view outlines the tip, the right one (its tip in front of the palm) does not
    contours = (_finger_outline(kp, 0), np.zeros((0, 2)))
    cfg = FusionConfig(tip_offset=None)
    res = DetectorFusion(rig, _NoDetector(), model, cfg).resolve(
        det, tips, SEEN, np.ones(5), SRC, None, outline, None, None, contours
    )
    assert res.source[1] == "detector"
    assert np.linalg.norm(res.tips[1] - kp[8]) < 7e-4
    # without the cap: the outline's depth on the short detected tip's ray
    res = DetectorFusion(rig, _NoDetector(), model, cfg).resolve(
        det, tips, SEEN, np.ones(5), SRC, None, outline
    )
    assert np.linalg.norm(res.tips[1] - kp[8]) > 0.0015
    old = FusionConfig(tip_offset=None, outline_depth=False)
    res = DetectorFusion(rig, _NoDetector(), model, old).resolve(
        det, tips, SEEN, np.ones(5), SRC, None, outline, None, None, contours
    )
    assert np.linalg.norm(res.tips[1] - kp[8]) > 0.003
