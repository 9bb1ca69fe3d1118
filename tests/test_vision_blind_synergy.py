"""The tracker's prediction of a finger hidden behind a held object (``fit.blind_synergy``):
how far it curls beside the fingers seen."""

from __future__ import annotations

import numpy as np
from test_vision_support import hand_pose_facing

from handbridge.hand import TIP_INDICES, HandPose
from handbridge.stereo import default_rig
from handbridge.vision import HandTracker, TrackerConfig


def _grasp(model):  # type: ignore[no-untyped-def]
    """A fit of fingers curled round a cylinder (index..ring) and its keypoints."""
    from handbridge.vision.model_fit import FitResult

    q = np.zeros(20)
    for f in (1, 2, 3, 4):
        q[4 * f + 1 : 4 * f + 4] = (1.2, 1.3, 0.87)
    q[17:20] = (0.3, 0.3, 0.2)  # the fit's little finger, unconstrained, near straight
    pose = HandPose(side=model.side, wrist_pose=hand_pose_facing(model, 0.5), angles=q)
    kp = model.forward(pose)
    return pose, kp, FitResult(pose, kp, kp[list(TIP_INDICES)], 0.1, True, 1)


def _merge(drv, fit, kp, rig, support, stray):  # type: ignore[no-untyped-def]
    """The estimate `FitDriver._merged` makes of ``fit``: contour points on the thumb,
    index..ring tips, and with ``stray`` one on the fit's little tip too."""
    from handbridge.vision.estimate import HandEstimate
    from handbridge.vision.model_fit import Silhouette

    pts = kp[[0, 4, 8, 12, 16] + ([20] if stray else [])]
    sils = tuple(Silhouette(np.zeros((4, 4)), np.zeros(2), uv, 1.0) for uv in rig.project(pts))
    _, count = drv.fitter.part_residuals(kp, sils)
    assert (count[4].max() > 0) == stray
    wrist = fit.pose.wrist_pose
    est = HandEstimate(np.full((5, 3), np.nan), np.zeros(5, bool), np.zeros(5), wrist, 1.0, ())
    return drv._merged(est, fit, sils, support, "fill", False, None, None)


def test_a_blind_little_finger_curls_to_the_depth_of_its_neighbour() -> None:
    """A little finger no contour point belongs to, beside a curled ring finger, is
    predicted with zero abduction and the ring's joint proportions, curled less than the
    ring (it is shorter) so that its tip lies at the ring tip's depth in front of the
    palm, not at the mean flexion of the fingers seen."""
    rig = default_rig()
    tracker = HandTracker(rig, TrackerConfig())
    drv, model = tracker._fit, tracker.model
    assert drv is not None
    _, kp, fit = _grasp(model)
    support = np.array([True, True, True, True, False])
    out = _merge(drv, fit, kp, rig, support, stray=False)
    assert not out.seen[4]
    wrist = fit.pose.wrist_pose
    hand = (out.tips - wrist[:3, 3]) @ wrist[:3, :3]  # tips in the hand frame
    sgn = 1.0 if model.side == "right" else -1.0
    assert abs(sgn * hand[4, 0] - sgn * hand[3, 0]) < 0.004  # depth along the palm normal
    from handbridge.vision.fit_driver import _synergy_angles

    blind = np.array([False, False, False, False, True])
    q = _synergy_angles(fit.pose.angles, blind, support, model)
    ring = fit.pose.angles[13:16]
    assert q[16] == 0.0
    assert 0.5 * ring.sum() <= q[17:20].sum() < 0.95 * ring.sum()
    np.testing.assert_allclose(q[17:20] / q[17:20].sum(), ring / ring.sum(), atol=1e-9)
    np.testing.assert_array_equal(q[:16], fit.pose.angles[:16])  # the others stay
