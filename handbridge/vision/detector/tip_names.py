"""Contour tips the detection names as other fingers, on frames without an accepted fit.

The contour names its tips from their order along the outline when it sees five, else
from the tip filter's predictions (`association.TipAssociation.identify`). A wrong name
(a hand seen mirrored on a cold start, a prediction that has drifted onto the next
finger) puts a precise measurement on the wrong finger, 3-12 cm off; with an accepted
fit the fit's silhouettes arbitrate, but on a frame whose fit is rejected nothing does.
The detector names fingers from the whole hand's appearance: a contour tip far from its
own finger's detected tip and much nearer another finger's is that finger's
(`renamed`). In tuning (capsule hands at other frames than the benchmark's, our renders
of other seeds) all 10 such tips were 27-126 mm off under their contour name, none of
the 565 others was taken (own-tip distance above 8-20 mm, the same).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig
from handbridge.vision.detector.fill_check import consistent_tips
from handbridge.vision.detector.stereo import StereoDetection

_TIPS = np.array(TIP_INDICES)


class Renamed(NamedTuple):
    """The contour's tips after the detection's names.

    Attributes:
        tips: (5, 3) [m] values, left camera frame.
        seen: (5,) bool measured by the contour under this name.
        source: per tip, one of `TIP_SOURCES`.
        moved: (5,) the finger each tip's value came from (its own index if unchanged).
    """

    tips: np.ndarray
    seen: np.ndarray
    source: tuple[str, ...]
    moved: np.ndarray


def renamed(
    rig: StereoRig,
    det: StereoDetection,
    tips: np.ndarray,
    seen: np.ndarray,
    source: tuple[str, ...],
    min_gap: float,
    ratio: float = 0.5,
    max_epipolar_px: float = 5.0,
) -> Renamed:
    """The contour's tips with the misnamed ones moved to the finger the detection names.

    A seen contour tip of finger f farther than ``min_gap`` [m] from f's detected tip,
    whose nearest detected tip is finger g's at less than ``ratio`` times that distance,
    is g's tip: it moves to g when g has no contour tip of its own (g is then seen,
    source "contour"), and f is left unseen (source "predicted", value unchanged: the
    fill decides). Only detected tips both views place on one point count (epipolar
    distance up to ``max_epipolar_px``, `fill_check.consistent_tips`); ``min_gap`` 0: off.

    Args:
        rig: the stereo rig.
        det: the frame's detection.
        tips: (5, 3) [m] the tracker's tips.
        seen: (5,) bool measured by the contour.
        source: per tip, its source so far.
        min_gap: [m] see above.
        ratio: see above.
        max_epipolar_px: [px] see above.
    """
    out = np.array(tips, dtype=np.float64)
    now = np.array(seen, dtype=bool)
    src = list(source)
    moved = np.arange(5)
    if min_gap <= 0:
        return Renamed(out, now, tuple(src), moved)
    ok = consistent_tips(rig, det, max_epipolar_px)
    detected = np.asarray(det.keypoints, dtype=np.float64)[_TIPS]
    contour = [f for f in range(5) if seen[f] and source[f] == "contour"]
    wrong: list[tuple[int, int]] = []
    for f in contour:
        if not ok[f] or not np.isfinite(tips[f]).all():
            continue
        d = np.where(
            ok, np.linalg.norm(np.nan_to_num(detected - tips[f], nan=np.inf), axis=1), np.inf
        )
        g = int(np.argmin(d))
        if d[f] > min_gap and g != f and d[g] < ratio * d[f]:
            wrong.append((f, g))
    for f, _ in wrong:
        now[f] = False
        src[f] = "predicted"
    taken = now.copy()  # fingers that keep a contour tip of their own
    for f, g in wrong:
        if not taken[g]:
            out[g] = tips[f]
            now[g] = taken[g] = True
            src[g] = "contour"
            moved[g] = f
    return Renamed(out, now, tuple(src), moved)
