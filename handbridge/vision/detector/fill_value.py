"""The value of a detected fingertip whose two views put it on different points.

On a frame whose fit was rejected, `DetectorFusion.resolve` fills the tips the contour
does not measure from the detection. A tip whose left and right keypoints lie off each
other's epipolar lines (`fill_check.tip_epipolar`) was placed on different points by the
two views (another finger, the palm, a guess behind an occluder in one of them):
triangulated, their disagreement along the baseline becomes depth, and the tip lands
centimetres off, mostly in depth. Withholding it (`FusionConfig.fill_epipolar_px`) loses a
visible tip. `on_fit_depth` gives it a value from what agrees: the rejected fit (rejected,
but near the hand: `fill_check.agrees_with_fit`) says how deep the tip lies and roughly
where; of the two views, the one whose 2D tip lies nearer the fit's projection agrees
with it, and the tip is placed on that view's ray at the fit tip's depth (that camera's
frame), keeping the detector's 2D precision in that view.
"""

from __future__ import annotations

import numpy as np

from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig
from handbridge.vision.detector.fill_check import tip_epipolar
from handbridge.vision.detector.stereo import StereoDetection

_TIPS = np.array(TIP_INDICES)


def point_on_ray(rig: StereoRig, view: int, uv: np.ndarray, depth: float) -> np.ndarray:
    """(3,) [m] the point of view ``view``'s ray through ``uv`` (2,) [px] at ``depth``
    [m] in that camera's frame, in the left camera frame."""
    cam = rig.left if view == 0 else rig.right
    ray = np.asarray(cam.rays(np.asarray(uv, dtype=np.float64).reshape(1, 2)))[0]
    point = ray * (depth / max(float(ray[2]), 1e-9))
    if view == 0:
        return point
    to_left = np.asarray(rig.right_to_left, dtype=np.float64)
    return np.asarray(to_left[:3, :3] @ point + to_left[:3, 3])


def on_fit_depth(
    rig: StereoRig,
    det: StereoDetection,
    rejected: np.ndarray | None,
    max_epipolar_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The detected tips, those whose views disagree moved onto one view's ray at the
    rejected fit's depth.

    A valid detected tip with a symmetric epipolar distance above ``max_epipolar_px``
    [px] whose rejected-fit tip is finite and in front of both cameras is placed on the
    ray of the view whose 2D tip lies nearer that fit tip's projection, at the fit tip's
    depth in that camera.

    Args:
        rig: the stereo rig.
        det: the frame's detection.
        rejected: (21, 3) [m] the rejected fit's keypoints (left camera frame), or None.
        max_epipolar_px: [px] the views agree up to this (0 or less: every tip kept).

    Returns:
        ``(tips (5, 3) [m], placed (5,) bool)``: the detected tips with the moved ones
        replaced, and which were moved.
    """
    tips = np.array(det.keypoints, dtype=np.float64)[_TIPS]
    placed = np.zeros(5, bool)
    if rejected is None or max_epipolar_px <= 0:
        return tips, placed
    fit = np.asarray(rejected, dtype=np.float64)[_TIPS]
    epi = tip_epipolar(rig, det)
    valid = np.asarray(det.valid, dtype=bool)[_TIPS]
    off = valid & np.isfinite(epi) & (epi > max_epipolar_px) & np.isfinite(fit).all(axis=1)
    if not off.any():
        return tips, placed
    uv_fit = rig.project(fit)
    views = (np.asarray(det.left.keypoints)[_TIPS], np.asarray(det.right.keypoints)[_TIPS])
    depth = (fit[:, 2], rig.to_right(fit)[:, 2])
    for i in np.flatnonzero(off):
        if not (depth[0][i] > 0 and depth[1][i] > 0):
            continue
        gaps = [float(np.linalg.norm(views[v][i] - uv_fit[v][i])) for v in (0, 1)]
        if not np.isfinite(gaps).any():
            continue
        v = int(np.nanargmin(gaps))
        tips[i] = point_on_ray(rig, v, views[v][i], float(depth[v][i]))
        placed[i] = True
    return tips, placed
