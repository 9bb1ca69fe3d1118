"""Fingertips measured at the far end of a sliver: a fingertip that shows in one view only
as a few pixels of skin beyond an object's edge (a sliver, or a small part cut off by
the object, `View.parts`) has too few outline points off the object for the fit to place
it: the fit's tip there is withheld, and its value is often 6-20 mm off in depth (one
pixel of disparity is about 7 mm at 0.6 m).

`sliver_tips` measures such a tip directly: the end of the part along the fitted finger's
direction in that view, the end of the hand's own outline (`Silhouette.outline`, the
object's edge left out) near the fitted tip in the other, triangulated. Both ends show the
tip sphere's rim where the bone's direction, square to the line of sight, leaves it; the
tip is one tip radius from the sphere's centre along the bone (for a finger turned 30
degrees toward the cameras about 4 mm from that rim point, in tuning the measured tips'
mean error 4.8 -> 2.5 mm). The measurement is kept only at its expected depth: the rim
point's distance from the fitted distal joint within ``bone_tol`` of the model's distal
bone (the measured point then lies where the finger can reach; a wrong pairing puts it
a centimetre or more nearer or farther). Units: pixels in the images, metres in space.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES

if TYPE_CHECKING:
    from handbridge.stereo import StereoRig
    from handbridge.vision.estimate import HandEstimate
    from handbridge.vision.model_fit import Silhouette
    from handbridge.vision.views import View


@dataclass(frozen=True)
class SliverTipConfig:
    """When a withheld fingertip is measured at a sliver's far end (`sliver_tips`)."""

    enabled: bool = True
    """Measure them at all (False: the fit's verdicts stand)."""
    near_px: float = 4.0
    """[px] a part's contour must come within this of the fitted tip's projection in the
    view it shows in (> 0)."""
    window_px: float = 6.0
    """[px] in the other view, the hand's own outline points within this of the fitted
    tip's projection are searched for the finger's end (> 0)."""
    end_px: float = 0.3
    """[px] the points within this of the farthest along the finger's direction are
    averaged to the end point (sub-pixel; >= 0)."""
    epipolar_px: float = 1.5
    """[px] the two ends must lie this close to each other's epipolar line (the far end
    of the finger seen in the other view, not a neighbour's tip or a knuckle of the
    outline near the fitted tip; mismatched ends were 3.4-5.6 px apart) (> 0)."""
    bone_tol: float = 0.005
    """[m] the measured rim point's distance from the fitted distal joint must be within
    this of the model's distal bone length (its expected depth) (tuning: 4-6 mm kept as
    many tips, 8 mm two more 10 mm off; > 0)."""

    def __post_init__(self) -> None:
        for name in ("near_px", "window_px", "epipolar_px", "bone_tol"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ConfigError(f"SliverTipConfig.{name} must be > 0, got {value!r}")
        if not self.end_px >= 0.0:
            raise ConfigError(f"SliverTipConfig.end_px must be >= 0, got {self.end_px!r}")


def _end(points: np.ndarray, direction: np.ndarray, end_px: float) -> np.ndarray:
    """(2,) [px] the mean of the ``points`` (N, 2) within ``end_px`` of the farthest
    along ``direction`` (2,) (unit)."""
    s = points @ direction
    return np.asarray(points[s >= s.max() - end_px].mean(axis=0))


def _rim_to_end(point: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(3,) the step, in tip radii, from the rim of a tip sphere seen at ``point`` (3,)
    [m] (where the bone's direction ``axis`` (3,) (unit), square to the line of sight,
    leaves the sphere: what both views' outline ends show) to the sphere's end along
    ``axis`` (the tip); zero for a bone along the line of sight."""
    sight = point / max(float(np.linalg.norm(point)), 1e-9)
    rim = axis - float(axis @ sight) * sight
    n = float(np.linalg.norm(rim))
    return axis - rim / n if n > 1e-6 else np.zeros(3)


def _sliver_near(view: View, uv: np.ndarray, near_px: float) -> np.ndarray | None:
    """The contour (N, 2) [px] of the sliver of ``view`` (a part, `View.parts`, on
    `View.slivers`) nearest the image point ``uv`` (2,), if it comes within ``near_px``
    of it."""
    if view.slivers is None:
        return None
    best, best_d = None, near_px
    h, w = view.slivers.shape
    for c in view.parts:
        q = np.rint(c - np.asarray(view.origin)).astype(np.int64)
        q = q[(q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)]
        if len(q) == 0 or not view.slivers[q[:, 1], q[:, 0]].any():
            continue
        d = float(np.hypot(*(c - uv).T).min())
        if d <= best_d:
            best, best_d = c, d
    return best


def sliver_tips(
    rig: StereoRig,
    config: SliverTipConfig,
    views: tuple[View, View],
    silhouettes: tuple[Silhouette, Silhouette],
    keypoints: np.ndarray,
    radii: np.ndarray,
    wanted: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Fingertips measured at the far end of a part shown beside an object in one view.

    For each finger of ``wanted`` (5,) bool: the part of one view (`View.parts`: slivers
    and parts cut off by an object) that comes within ``near_px`` of the fitted tip's
    projection, its end along the fitted distal bone's projected direction; in the other
    view (where no part is that near) the end along that view's direction of the hand's
    own outline points (``silhouettes``' ``outline``) within ``window_px`` of the fitted
    tip; the two ends, within ``epipolar_px`` of each other's epipolar line,
    triangulated (the tip sphere's rim) and moved to the sphere's end along the fitted
    bone (``radii``). Kept where the rim point's distance from the fitted distal joint
    is within ``bone_tol`` of the fitted distal bone's length.

    Args:
        rig: the stereo rig (left camera frame).
        config: the settings.
        views: left and right `View` (their parts, full-image px).
        silhouettes: left and right `Silhouette` of the fit (their ``outline``).
        keypoints: (21, 3) [m] the fitted hand's keypoints.
        radii: (5,) [m] the fingers' tip radii (FINGERS order).
        wanted: (5,) bool the fingers to measure.

    Returns:
        (5, 3) [m] the measured tips (NaN where none) and (5,) bool where one was kept.
    """
    out = np.full((5, 3), np.nan)
    ok = np.zeros(5, bool)
    if not config.enabled or not np.any(wanted):
        return out, ok
    tips = np.asarray(keypoints)[list(TIP_INDICES)]
    dips = np.asarray(keypoints)[[i - 1 for i in TIP_INDICES]]
    uv_tip = rig.project(tips)
    uv_dip = rig.project(dips)
    for f in np.flatnonzero(wanted):
        near = [_sliver_near(v, uv_tip[k][f], config.near_px) for k, v in enumerate(views)]
        if (near[0] is None) == (near[1] is None):
            continue  # no part near the tip, or parts in both views: not a sliver's end
        a = 0 if near[0] is not None else 1
        b = 1 - a
        outline = silhouettes[b].outline
        if outline is None or len(outline) == 0:
            continue
        close = outline[np.hypot(*(outline - uv_tip[b][f]).T) <= config.window_px]
        if len(close) == 0:
            continue
        ends = [np.zeros(2), np.zeros(2)]
        for k, pts in ((a, near[a]), (b, close)):
            d = uv_tip[k][f] - uv_dip[k][f]
            n = float(np.hypot(*d))
            if not n > 0.0 or pts is None:
                break
            ends[k] = _end(pts, d / n, config.end_px)
        else:
            if float(rig.epipolar_distance(ends[0][None], ends[1][None])[0]) > config.epipolar_px:
                continue  # the other view's end is another point of the hand
            p = rig.triangulate(ends[0][None], ends[1][None], "midpoint")[0]
            if not np.isfinite(p).all():
                continue
            bone = max(float(np.linalg.norm(tips[f] - dips[f])), 1e-9)
            if abs(float(np.linalg.norm(p - dips[f])) - bone) <= config.bone_tol:
                out[f] = p + float(radii[f]) * _rim_to_end(p, (tips[f] - dips[f]) / bone)
                ok[f] = True
    return out, ok


def with_sliver_tips(
    est: HandEstimate, tips: np.ndarray, ok: np.ndarray, confidence: float
) -> HandEstimate:
    """``est`` with the tips (5, 3) [m] of ``ok`` (5,) bool (`sliver_tips`) measured: seen,
    at ``confidence``, flagged ``"model_fitted"`` (the tracker then reports them from the
    fit)."""
    if not np.any(ok):
        return est
    est = replace(
        est,
        tips=np.where(ok[:, None], tips, est.tips),
        seen=est.seen | ok,
        confidence=np.where(ok, confidence, est.confidence),
    )
    est = est.flagged("model_fitted")
    return est.unflagged("predicted") if est.seen.all() else est


__all__ = ["SliverTipConfig", "sliver_tips", "with_sliver_tips"]
