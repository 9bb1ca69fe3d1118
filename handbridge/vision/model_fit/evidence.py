"""What the images say about a fit beyond its rms: which fitted tips they show (a hand
beside an object), which hand parts its contour points belong to, and whether a fit
rejected on its rms still holds as a partial fit (a hand partly hidden).

Each judgement takes the capsules of the fitted hand (`geometry.capsules_at`, projected
by `geometry.project_capsules`) and the two `Silhouette`; `SilhouetteFitter` wraps them.
Units: pixels in the images, metres in space.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.jit import njit
from handbridge.vision.model_fit.config import PartialFitConfig, TipEvidenceConfig
from handbridge.vision.model_fit.geometry import (
    _EVERYWHERE,
    _N_SEG,
    Capsules,
    ProjectedCapsules,
    _nearest_capsules,
    _points,
)
from handbridge.vision.model_fit.silhouette import Silhouette


class PartialFit(NamedTuple):
    """The verdict on a fit rejected on its rms (`SilhouetteFitter.partial`).

    Attributes:
        accepted: the palm and the depth agree: the pose may be used (the palm, and
            the fingers in ``fingers``).
        fingers: (5,) bool fingers (FINGERS order) whose contour points fit.
        palm_rms_px: (2,) [px] rms of the palm's contour residuals per view.
        depth: [m] median distance of the triangulated contour points to the model's
            surface (inf without points).
    """

    accepted: bool
    fingers: np.ndarray
    palm_rms_px: np.ndarray
    depth: float


@njit
def _outline_counts(
    c: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    ra: np.ndarray,
    rb: np.ndarray,
    distal: np.ndarray,
    support_px: float,
) -> np.ndarray:
    """(F,) how many outline points ``c`` (N, 2) [px] lie within ``support_px`` of the
    projected capsules ``distal`` (F,) (capsules as in `_nearest_capsules`) and nearest
    to them; only points near those capsules' far ends are searched."""
    f_n = len(distal)
    centres = np.empty((f_n, 2))
    reach = np.empty(f_n)
    for f in range(f_n):
        centres[f] = b[distal[f]]
        reach[f] = 2.0 * rb[distal[f]] + support_px + 1.0
    near, r = _nearest_capsules(c, a, b, ra, rb, centres, reach)
    out = np.zeros(f_n, np.int64)
    for i in range(len(c)):
        if near[i] >= 0 and abs(r[i]) <= support_px:
            for f in range(f_n):
                if near[i] == distal[f]:
                    out[f] += 1
    return out


@njit
def _depth_medians(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, radii: np.ndarray, distal: np.ndarray
) -> np.ndarray:
    """(F,) [m] the median distance to the surface of the 3D points ``p`` (N, 3) lying
    nearest to each capsule ``distal`` (F,) and within 1 cm of it (capsules as in
    `_nearest_capsules`, constant radii); NaN where fewer than three."""
    f_n = len(distal)
    centres = np.empty((f_n, 3))
    reach = np.empty(f_n)
    for f in range(f_n):
        centres[f] = b[distal[f]]
        reach[f] = 2.0 * radii[distal[f]] + 0.01
    near, d = _nearest_capsules(p, a, b, radii, radii, centres, reach)
    out = np.full(f_n, np.nan)
    for f in range(f_n):
        sel = np.abs(d[near == distal[f]])
        sel = sel[sel < 0.01]
        if len(sel) >= 3:
            out[f] = np.median(sel)
    return out


def tip_outline_counts(
    projected: tuple[ProjectedCapsules, ProjectedCapsules],
    views: tuple[Silhouette, Silhouette],
    support_px: float,
) -> np.ndarray:
    """(2, 5) per view (left, right) and finger (FINGERS order): how many points of the
    hand's own outline (`Silhouette.outline`; the sub-sampled contour where none was
    kept) lie within ``support_px`` [px] of the finger's distal capsule and nearest to
    it (as `tip_evidence` counts them)."""
    distal = 3 * np.arange(5) + 2
    out = np.zeros((2, 5), np.int64)
    for k, (sil, caps) in enumerate(zip(views, projected, strict=True)):
        c = sil.contour if sil.outline is None else sil.outline
        if len(c):
            out[k] = _outline_counts(_points(c, 2), *caps, distal, support_px)
    return out


def tip_evidence(
    capsules: Capsules,
    projected: tuple[ProjectedCapsules, ProjectedCapsules],
    views: tuple[Silhouette, Silhouette],
    points: ArrayLike,
    cfg: TipEvidenceConfig,
) -> np.ndarray:
    """(5,) bool: which fitted tips the images show, for a hand beside an object.

    A tip counts as seen when, in both views, at least ``support_points`` points of the
    hand's own outline (`Silhouette.outline`, the object's edge left out; the sub-sampled
    contour where none was kept) lie within ``support_px`` of its distal capsule's
    projected surface and nearest to it (the tip forms the outline: a fingertip curled in
    front of the palm or behind the object does not), and the triangulated contour
    ``points`` (M, 3) [m] does not contradict it: where at least three points lie nearest
    to that capsule (within 1 cm), their median distance to its surface is within
    ``support_depth``.

    Args:
        capsules: the fitted hand's capsules (left camera frame).
        projected: ``capsules`` in the left and right view.
        views: left and right `Silhouette`.
        points: (M, 3) [m] triangulated contour points (NaN rows ignored).
        cfg: the evidence settings.
    """
    a, b, radii = capsules
    distal = 3 * np.arange(5) + 2
    ok = np.ones(5, bool)
    for sil, caps in zip(views, projected, strict=True):
        c = sil.contour if sil.outline is None else sil.outline
        if len(c) == 0:
            return np.zeros(5, bool)
        counts = _outline_counts(_points(c, 2), *caps, distal, cfg.support_px)
        ok &= counts >= cfg.support_points
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    depth = _depth_medians(_points(p[np.isfinite(p).all(axis=1)], 3), a, b, radii, distal)
    return ok & ~(depth > cfg.support_depth)  # NaN (too few points): no say


def part_residuals(
    projected: tuple[ProjectedCapsules, ProjectedCapsules],
    views: tuple[Silhouette, Silhouette],
) -> tuple[np.ndarray, np.ndarray]:
    """Contour residuals by hand part: (6, 2) rms [px] and (6, 2) counts of the contour
    points of each view (columns left, right) whose nearest projected primitive belongs
    to each part (rows: thumb..little, palm with thenar).

    Each contour point's residual is its signed distance to the nearest capsule surface,
    as in the fit (NaN rms where a part has no point).

    Args:
        projected: the hand's capsules in the left and right view.
        views: left and right `Silhouette`.
    """
    part = np.where(np.arange(_N_SEG) < 15, np.arange(_N_SEG) // 3, 5)
    rms = np.full((6, 2), np.nan)
    count = np.zeros((6, 2), np.intp)
    for v, sil in enumerate(views):
        near, r = _nearest_capsules(_points(sil.contour, 2), *projected[v], *_EVERYWHERE[2])
        for g in range(6):
            m = part[near] == g
            count[g, v] = int(m.sum())
            if count[g, v]:
                rms[g, v] = float(np.sqrt(np.mean(r[m] ** 2)))
    return rms, count


def partial_fit(
    rms: np.ndarray,
    count: np.ndarray,
    depth: float,
    fit_rms_px: float,
    finite: bool,
    cfg: PartialFitConfig,
) -> PartialFit:
    """The verdict on a fit rejected on its rms as a partial fit of a hand partly hidden
    by an object (see ``PartialFitConfig``).

    Accepted when the fit is ``finite``, its rms ``fit_rms_px`` within
    ``partial_rms_px``, the palm's contour residuals within ``partial_palm_rms_px`` in
    both views (at least 8 points each) and ``depth`` [m] (the median distance of the
    triangulated contour to the model's surface; inf without enough points) within
    ``partial_depth``; ``fingers`` names the fingers whose own contour points fit
    (``part_rms_px``, ``part_points``).

    Args:
        rms, count: (6, 2) per part and view, as `part_residuals`.
        depth: [m] see above.
        fit_rms_px: [px] the fit's rms.
        finite: the fitted keypoints are finite.
        cfg: the partial-fit settings.
    """
    fingers = (count[:5].min(axis=1) >= cfg.part_points) & (
        np.nan_to_num(rms[:5], nan=np.inf).max(axis=1) <= cfg.part_rms_px
    )
    palm = rms[5]
    ok = bool(
        finite
        and fit_rms_px <= cfg.partial_rms_px
        and count[5].min() >= 8
        and np.nan_to_num(palm, nan=np.inf).max() <= cfg.partial_palm_rms_px
        and depth <= cfg.partial_depth
    )
    return PartialFit(ok, fingers & ok, palm, depth)


__all__ = ["PartialFit", "part_residuals", "partial_fit", "tip_evidence", "tip_outline_counts"]
