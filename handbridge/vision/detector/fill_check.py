"""Whether a detected fingertip may fill a tip the silhouette fit could not report.

On a frame whose fit is rejected, `DetectorFusion.resolve` reports the detector's tips
(moved onto the outline where one is near) for the tips the contour does not measure;
nothing else checks them there. A tip triangulated from two views that put it on
different points (another finger, the object, the other hand in one view) lands far
from the hand: its left and right keypoints then lie off each other's epipolar lines,
while the rest of the detection pairs well (the pairing gates only the median over all
21 keypoints, `StereoDetectionConfig.max_epipolar`); a detection of another hand-like
thing, or paired wrongly as a whole, lies far from the hand. Two checks, each against
evidence the tracker holds anyway:

- `agrees_with_fit`: the detected hand as a whole lies near this frame's rejected fit
  (`rejected_keypoints`: rejected, but usually near the hand);
- `consistent_tips`: the tip's own epipolar residual is within the detector's noise
  (off by default, `FusionConfig.fill_epipolar_px`: it withholds visible tips).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig
from handbridge.vision.detector.stereo import StereoDetection

_TIPS = np.array(TIP_INDICES)


def tip_epipolar(rig: StereoRig, det: StereoDetection) -> np.ndarray:
    """(5,) [px] each detected tip's symmetric epipolar distance between its left and
    right keypoints (NaN where a view has no finite keypoint)."""
    uv_l = np.asarray(det.left.keypoints, dtype=np.float64)[_TIPS]
    uv_r = np.asarray(det.right.keypoints, dtype=np.float64)[_TIPS]
    ok = np.isfinite(uv_l).all(axis=1) & np.isfinite(uv_r).all(axis=1)
    out = np.full(5, np.nan)
    if ok.any():
        out[ok] = rig.epipolar_distance(uv_l[ok], uv_r[ok], symmetric=True)
    return out


def consistent_tips(rig: StereoRig, det: StereoDetection, max_epipolar_px: float) -> np.ndarray:
    """(5,) bool the detected tips both views place on one point: valid, with an
    epipolar distance (`tip_epipolar`) of at most ``max_epipolar_px`` [px] (0 or less:
    every valid tip)."""
    valid = np.asarray(det.valid, dtype=bool)[_TIPS]
    if max_epipolar_px <= 0:
        return valid
    epi = tip_epipolar(rig, det)
    return valid & np.isfinite(epi) & (epi <= max_epipolar_px)


class _Fit(Protocol):
    """A model fit's result (`SilhouetteFitter.fit`): its keypoints and verdict."""

    @property
    def keypoints(self) -> np.ndarray: ...

    @property
    def accepted(self) -> bool: ...


class _Driver(Protocol):
    """The tracker's fit stage (`handbridge.vision.fit_driver.FitDriver`)."""

    @property
    def last_fit(self) -> tuple[object, _Fit, object] | None: ...


def rejected_keypoints(driver: _Driver | None) -> np.ndarray | None:
    """(21, 3) [m] the keypoints of this frame's fit when it was rejected, from the fit
    stage after this frame's fit (``last_fit``: this frame's (views, result, contour),
    or None), else None (no fit stage, no fit, or an accepted one)."""
    last = None if driver is None else driver.last_fit
    if last is None or last[1].accepted:
        return None
    return np.asarray(last[1].keypoints, dtype=np.float64)


def agrees_with_fit(det: StereoDetection, rejected: np.ndarray | None, gate: float) -> bool:
    """Whether the detected hand lies where the rejected fit put it: the median distance
    over its valid keypoints at most ``gate`` [m] (no fit, no valid keypoint, or ``gate``
    0: yes). A rejected fit is usually near the hand (in tuning 31 mm at most where the
    detection's fills were right); a detection far from it is another hand or a wrong
    pairing."""
    if rejected is None or gate <= 0:
        return True
    ok = np.asarray(det.valid, dtype=bool) & np.isfinite(rejected).all(axis=1)
    if not ok.any():
        return True
    d = np.linalg.norm(np.asarray(det.keypoints)[ok] - rejected[ok], axis=1)
    return bool(np.median(d) <= gate)
