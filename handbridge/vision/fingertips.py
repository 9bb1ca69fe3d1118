"""Fingertips on a hand contour: multi-scale k-curvature, convex maxima, circle fits (5.3).

For every contour point p_i and several arc distances k, the k-curvature is the cosine
of the angle between p_{i-k} - p_i and p_{i+k} - p_i (1 for a needle, -1 for a straight
line). As in the thesis, the *least* sharp scale counts (the minimum over k), so a tip
must be sharp at every scale. Candidates are convex local maxima above a threshold; the
best five are kept. Each candidate's position is refined by a circle fit to the contour
arc around it (a fingertip silhouette is the outline of a sphere): the circle's centre is
the projection of the tip sphere's centre, which, unlike the extreme contour point, is
the same 3D point in both cameras.

Contours follow `contours` conventions (positive signed area, uniform arc spacing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import maximum_filter1d

from handbridge.errors import ConfigError


@dataclass(frozen=True)
class FingertipConfig:
    """Settings of the fingertip detector (lengths relative to the tip radius in px).

    Attributes:
        scales: k distances as multiples of the expected tip radius r [px].
        min_sharpness: smallest k-curvature (cosine) of a candidate; 0.5 = 60 deg.
        min_separation: least arc distance between two candidates, multiples of r.
        fit_half_arc: half arc length of the circle fit, multiples of r.
        axis_scale: arc distance (multiples of r) of the two points whose midpoint marks
            the finger axis behind the tip.
        max_tips: at most this many candidates (five fingers).
        combine: how scales combine in the k-curvature ("min" as in the thesis, or "max").
        touching_sharpness: when fewer than `max_tips` are found, a second pass accepts
            points whose sharpest convex scale reaches this (None: no second pass).
        touching_separation: least arc distance of second-pass tips, multiples of r.
    """

    scales: tuple[float, ...] = (3.0, 4.0, 5.0)
    min_sharpness: float = 0.3
    min_separation: float = 3.0
    fit_half_arc: float = 1.25
    axis_scale: float = 4.0
    max_tips: int = 5
    combine: Literal["min", "max"] = "min"
    touching_sharpness: float | None = 0.7
    touching_separation: float = 1.8

    def __post_init__(self) -> None:
        if not self.scales or min(self.scales) <= 0:
            raise ConfigError(f"fingertip scales must be positive, got {self.scales}")
        if not -1.0 <= self.min_sharpness <= 1.0:
            raise ConfigError(
                f"fingertip min_sharpness must be in [-1, 1], got {self.min_sharpness}"
            )
        if self.min_separation <= 0 or self.fit_half_arc <= 0 or self.axis_scale <= 0:
            raise ConfigError("fingertip min_separation, fit_half_arc, axis_scale must be > 0")
        if not 1 <= self.max_tips <= 10:
            raise ConfigError(f"fingertip max_tips must be in 1..10, got {self.max_tips}")


class TipCandidates(NamedTuple):
    """Fingertip candidates of one contour, in contour order.

    Attributes:
        samples: (K,) contour indices of the curvature maxima.
        sharpness: (K,) k-curvature (cosine, min over scales).
        centre: (K, 2) [px] fitted tip-circle centres.
        radius: (K,) [px] fitted radii.
        apex: (K, 2) [px] the tip's extreme point: centre + radius * axis direction.
        direction: (K, 2) unit finger axis directions (base toward tip) in the image.
    """

    samples: np.ndarray
    sharpness: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    apex: np.ndarray
    direction: np.ndarray

    @classmethod
    def empty(cls) -> TipCandidates:
        """No candidates."""
        z = np.zeros((0, 2))
        return cls(np.zeros(0, int), np.zeros(0), z, np.zeros(0), z, z)

    def take(self, sel: ArrayLike) -> TipCandidates:
        """The candidates at positions ``sel``."""
        s = np.asarray(sel, dtype=int)
        return TipCandidates(*(np.asarray(f)[s] for f in self))


def k_curvature(
    contour: ArrayLike, ks: ArrayLike, combine: Literal["min", "max"] = "min"
) -> tuple[np.ndarray, np.ndarray]:
    """Multi-scale k-curvature of a closed contour.

    Args:
        contour: (N, 2) [px] positively oriented closed contour.
        ks: (S,) integer offsets in samples.
        combine: "min": the least sharp scale counts and a point must be convex at every
            scale (the thesis); "max": the sharpest convex scale counts (finds tips of
            fingers that touch their neighbours, whose valleys are shallow).
    Returns:
        sharpness (N,) cos(angle(p_{i-k} - p_i, p_{i+k} - p_i)) combined over scales,
        and convex (N,) bool.
    """
    cos, cross = _per_scale(contour, ks)
    return _combine(cos, cross, combine)


def _per_scale(contour: ArrayLike, ks: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(S, N) cosines and turn cross products of the k-vectors at every scale."""
    p = np.asarray(contour, dtype=np.float64)
    n = len(p)
    kk = [int(v) % n for v in np.asarray(ks, dtype=int).ravel()]
    big = max(kk) if kk else 0
    # wrapped copy: p_{i-k} and p_{i+k} are slices of it (no modulo gathers)
    pad = np.concatenate([p[n - big :], p, p[:big]]) if big else p
    x, y = p[:, 0], p[:, 1]
    s_count = len(kk)
    ax = np.empty((s_count, n))
    ay = np.empty((s_count, n))
    bx = np.empty((s_count, n))
    by = np.empty((s_count, n))
    for j, k in enumerate(kk):
        ax[j] = pad[big - k : big - k + n, 0]
        ay[j] = pad[big - k : big - k + n, 1]
        bx[j] = pad[big + k : big + k + n, 0]
        by[j] = pad[big + k : big + k + n, 1]
    ax -= x
    ay -= y
    bx -= x
    by -= y
    norm = np.sqrt((ax * ax + ay * ay) * (bx * bx + by * by))
    cos = (ax * bx + ay * by) / np.maximum(norm, 1e-12)
    cross = ay * bx - ax * by  # (p_i - p_{i-k}) x (p_{i+k} - p_i)
    return cos, cross


def _combine(cos: np.ndarray, cross: np.ndarray, combine: str) -> tuple[np.ndarray, np.ndarray]:
    if combine == "min":
        return cos.min(axis=0), np.asarray((cross > 0).all(axis=0))
    c = np.where(cross > 0, cos, -1.0)
    return c.max(axis=0), np.asarray((cross > 0).any(axis=0))


def fit_circles(
    points: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic (Kasa) circle fit of K point sets at once.

    Args:
        points: (K, L, 2) [px].
        weights: (K, L) non-negative weights (0 leaves a point out); all 1 when None.
    Returns:
        centres (K, 2) and radii (K,) [px].
    """
    wt = np.ones(points.shape[:2]) if weights is None else np.asarray(weights, dtype=np.float64)
    sw = np.maximum(wt.sum(axis=1), 1e-12)
    px, py = points[..., 0], points[..., 1]
    mx = (wt * px).sum(axis=1) / sw
    my = (wt * py).sum(axis=1) / sw
    qx = px - mx[:, None]
    qy = py - my[:, None]
    z = qx * qx + qy * qy
    # x^2 + y^2 = A x + B y + C in centred coordinates: the weighted normal equations
    # decouple (sum w qx = sum w qy = 0), a 2x2 system for (A, B) and C = mean z
    wx, wy = wt * qx, wt * qy
    sxx = (wx * qx).sum(axis=1) + 1e-9
    syy = (wy * qy).sum(axis=1) + 1e-9
    sxy = (wx * qy).sum(axis=1)
    rx = (wx * z).sum(axis=1)
    ry = (wy * z).sum(axis=1)
    det = sxx * syy - sxy * sxy
    det = np.where(np.abs(det) < 1e-18, 1e-18, det)
    a = (syy * rx - sxy * ry) / det
    b = (sxx * ry - sxy * rx) / det
    cc = (wt * z).sum(axis=1) / sw
    c = np.column_stack([0.5 * a, 0.5 * b])
    r = np.sqrt(np.maximum(cc + (c * c).sum(axis=1), 0.0))
    mean = np.column_stack([mx, my])[:, None, :]
    return c + mean[:, 0, :], r


def detect_fingertips(
    contour: ArrayLike,
    tip_radius_px: float,
    step: float = 1.0,
    config: FingertipConfig | None = None,
) -> TipCandidates:
    """Fingertip candidates of a hand contour, best `max_tips`, returned in contour order.

    Args:
        contour: (N, 2) [px] positively oriented, arc spacing ``step`` px.
        tip_radius_px: expected radius of a fingertip in the image [px].
        step: arc spacing of the contour [px].
        config: detector settings.
    """
    cfg = config or FingertipConfig()
    p = np.asarray(contour, dtype=np.float64)
    n = len(p)
    r = max(float(tip_radius_px), 1.0) / step  # radius in samples
    ks = np.unique(np.maximum(np.round(np.asarray(cfg.scales) * r), 2).astype(int))
    if n < 4 * int(ks.max()) + 4:
        return TipCandidates.empty()
    cos, cross = _per_scale(p, ks)
    sharp, convex = _combine(cos, cross, cfg.combine)
    score = np.where(convex, sharp, -2.0)
    sep = max(int(np.rint(cfg.min_separation * r)), 3)
    peak = (score >= maximum_filter1d(score, size=2 * sep + 1, mode="wrap")) & (
        score >= cfg.min_sharpness
    )
    idx = np.flatnonzero(peak)
    # plateaus give neighbouring peaks: keep the best, greedily, at least sep apart
    idx = idx[np.argsort(-score[idx], kind="stable")]
    keep: list[int] = []
    for i in idx.tolist():
        if all(min(abs(i - j), n - abs(i - j)) > sep for j in keep):
            keep.append(i)
        if len(keep) == cfg.max_tips:
            break
    if len(keep) < cfg.max_tips and cfg.touching_sharpness is not None:
        # fingers that touch their neighbours have shallow valleys, and the largest
        # scale then spans two fingers: accept tips that are sharp at their best scale
        # (stricter threshold, closer spacing)
        sharp2, _ = _combine(cos, cross, "max")
        sep2 = max(int(np.rint(cfg.touching_separation * r)), 3)
        peak2 = (sharp2 >= maximum_filter1d(sharp2, size=2 * sep2 + 1, mode="wrap")) & (
            sharp2 >= cfg.touching_sharpness
        )
        idx2 = np.flatnonzero(peak2)
        for i in idx2[np.argsort(-sharp2[idx2], kind="stable")].tolist():
            if all(min(abs(i - j), n - abs(i - j)) > sep2 for j in keep):
                keep.append(i)
                sharp[i] = sharp2[i]
            if len(keep) == cfg.max_tips:
                break
    if not keep:
        return TipCandidates.empty()
    sel = np.sort(np.asarray(keep, dtype=int))
    # circle fit on the tip arc, centred on the curvature maximum: a first fit on
    # +-r, then one on +-fit_half_arc times each tip's own fitted radius (thin fingers
    # have a shorter cap arc than the expected radius suggests)
    h = max(int(np.rint(cfg.fit_half_arc * r * 1.6)), 3)
    offs = np.arange(-h, h + 1)[None, :]
    win = (sel[:, None] + offs) % n
    pts = p[win]
    first = np.abs(offs) <= max(r, 2.0)
    centre, radius = fit_circles(pts, np.broadcast_to(first, pts.shape[:2]).astype(float))
    half = np.clip(cfg.fit_half_arc * radius / step, 2.0, h)
    centre, radius = fit_circles(pts, (np.abs(offs) <= half[:, None]).astype(float))
    ka = max(int(np.rint(cfg.axis_scale * r)), h + 1)
    axis_pt = 0.5 * (p[(sel - ka) % n] + p[(sel + ka) % n])
    d = p[sel] - axis_pt
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    apex = centre + radius[:, None] * d
    return TipCandidates(sel, sharp[sel], centre, radius, apex, d)


def arc_gaps(index: ArrayLike, n: int) -> np.ndarray:
    """Cyclic gaps (K,) [samples] from each sorted contour index to the next one."""
    i = np.asarray(index, dtype=int)
    return (np.roll(i, -1) - i) % n


def order_five(index: ArrayLike, n: int) -> np.ndarray | None:
    """Identities of five tips in contour order, from the gaps along the contour.

    The largest cyclic gap lies between the little finger and the thumb (around the
    palm); of its two ends, the thumb is the one whose other gap (to the index) is the
    larger, since the thumb-index valley is deeper than the ring-little one.

    Args:
        index: (5,) sorted contour indices of five tips; n: contour length.
    Returns:
        (5,) positions into ``index`` in FINGERS order (thumb, index, middle, ring,
        little), or None when not five tips.
    """
    i = np.asarray(index, dtype=int)
    if len(i) != 5:
        return None
    g = arc_gaps(i, n)
    big = int(np.argmax(g))  # gap from tip `big` to tip `big+1`
    seq = np.roll(np.arange(5), -(big + 1))  # starts right after the big gap
    # seq[0] and seq[4] bound the big gap; gap(seq0->seq1) vs gap(seq3->seq4)
    first = g[seq[0]]
    last = g[seq[3]]
    return seq if first > last else seq[::-1].copy()
