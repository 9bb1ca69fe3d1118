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

from handbridge.errors import ConfigError
from handbridge.jit import njit


@dataclass(frozen=True)
class FingertipConfig:
    """Settings of the fingertip detector (lengths relative to the tip radius in px)."""

    scales: tuple[float, ...] = (3.0, 4.0, 5.0)
    """K distances as multiples of the expected tip radius r [px]."""
    min_sharpness: float = 0.3
    """Smallest k-curvature (cosine) of a candidate; 0.5 = 60 deg."""
    min_separation: float = 3.0
    """Least arc distance between two candidates, multiples of r."""
    fit_half_arc: float = 1.25
    """Half arc length of the circle fit, multiples of r."""
    axis_scale: float = 4.0
    """Arc distance (multiples of r) of the two points whose midpoint marks the finger axis
    behind the tip."""
    axis_arc: float = 4.0
    """Arc distance (multiples of the tip's own fitted radius) either side of the tip of
    the two contour points whose midpoint, with the circle centre, gives ``axis``."""
    max_tips: int = 5
    """At most this many candidates (five fingers)."""
    combine: Literal["min", "max"] = "min"
    """How scales combine in the k-curvature ("min" as in the thesis, or "max")."""
    touching_sharpness: float | None = 0.7
    """When fewer than `max_tips` are found, a second pass accepts points whose sharpest convex
    scale reaches this (None: no second pass)."""
    touching_separation: float = 1.8
    """Least arc distance of second-pass tips, multiples of r."""

    def __post_init__(self) -> None:
        if not self.scales or min(self.scales) <= 0:
            raise ConfigError(f"fingertip scales must be positive, got {self.scales}")
        if not -1.0 <= self.min_sharpness <= 1.0:
            raise ConfigError(
                f"fingertip min_sharpness must be in [-1, 1], got {self.min_sharpness}"
            )
        if min(self.min_separation, self.fit_half_arc, self.axis_scale, self.axis_arc) <= 0:
            raise ConfigError(
                "fingertip min_separation, fit_half_arc, axis_scale, axis_arc must be > 0, got "
                f"{self.min_separation}, {self.fit_half_arc}, {self.axis_scale}, {self.axis_arc}"
            )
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
        axis: (K, 2) unit directions of the distal finger's axis (base toward tip): from
            the midpoint of the contour points ``axis_arc`` fitted radii of arc either side
            of the tip to the circle centre (both on the axis, which the curvature maximum
            behind ``direction`` need not be).
    """

    samples: np.ndarray
    sharpness: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    apex: np.ndarray
    direction: np.ndarray
    axis: np.ndarray

    @classmethod
    def empty(cls) -> TipCandidates:
        """No candidates."""
        z = np.zeros((0, 2))
        return cls(np.zeros(0, int), np.zeros(0), z, np.zeros(0), z, z, z)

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
    if np.asarray(ks).size == 0:
        raise ConfigError("k_curvature needs at least one offset k, got none")
    cos, cross = _per_scale(contour, ks)
    return _combine(cos, cross, combine)


def _per_scale(contour: ArrayLike, ks: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(S, N) cosines and turn cross products of the k-vectors at every scale."""
    p = np.ascontiguousarray(contour, dtype=np.float64)
    n = len(p)
    kk = np.array([int(v) % n for v in np.asarray(ks, dtype=int).ravel()], dtype=np.int64)
    return _per_scale_kernel(p, kk)


@njit
def _per_scale_kernel(p: np.ndarray, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """k-vectors a = p_{i-k} - p_i, b = p_{i+k} - p_i of a closed contour (N, 2) [px]
    for every offset in ``ks`` (S,): cos(a, b) and the turn a_y b_x - a_x b_y, (S, N)."""
    n = len(p)
    s_count = len(ks)
    cos = np.empty((s_count, n))
    cross = np.empty((s_count, n))
    for j in range(s_count):
        k = ks[j]
        for i in range(n):
            lo = i - k if i >= k else i - k + n
            hi = i + k if i + k < n else i + k - n
            ax = p[lo, 0] - p[i, 0]
            ay = p[lo, 1] - p[i, 1]
            bx = p[hi, 0] - p[i, 0]
            by = p[hi, 1] - p[i, 1]
            norm = np.sqrt((ax * ax + ay * ay) * (bx * bx + by * by))
            cos[j, i] = (ax * bx + ay * by) / max(norm, 1e-12)
            cross[j, i] = ay * bx - ax * by  # (p_i - p_{i-k}) x (p_{i+k} - p_i)
    return cos, cross


def _combine(cos: np.ndarray, cross: np.ndarray, combine: str) -> tuple[np.ndarray, np.ndarray]:
    return _combine_kernel(cos, cross, combine == "min")


@njit
def _combine_kernel(
    cos: np.ndarray, cross: np.ndarray, use_min: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Sharpness (N,) and convexity (N,) over scales: the least sharp scale, convex at
    every scale (``use_min``), or the sharpest convex scale, convex at any scale."""
    s_count, n = cos.shape
    sharp = np.empty(n)
    convex = np.empty(n, np.bool_)
    for i in range(n):
        if use_min:
            v = cos[0, i]
            ok = cross[0, i] > 0
            for j in range(1, s_count):
                v = min(v, cos[j, i])
                ok = ok and cross[j, i] > 0
        else:
            v = cos[0, i] if cross[0, i] > 0 else -1.0
            ok = cross[0, i] > 0
            for j in range(1, s_count):
                v = max(v, cos[j, i] if cross[j, i] > 0 else -1.0)
                ok = ok or cross[j, i] > 0
        sharp[i] = v
        convex[i] = ok
    return sharp, convex


@njit
def _peaks_by_score(score: np.ndarray, sep: int, threshold: float) -> np.ndarray:
    """Indices of the cyclic local maxima (window +-sep) of ``score`` at or above
    ``threshold``, best first (ties in index order)."""
    n = len(score)
    idx = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        v = score[i]
        if v < threshold:
            continue
        top = v
        for o in range(-sep, sep + 1):
            top = max(top, score[(i + o) % n])
        if v >= top:
            idx[m] = i
            m += 1
    idx = idx[:m]
    return idx[np.argsort(-score[idx], kind="mergesort")]


@njit
def _keep_apart(idx: np.ndarray, keep: np.ndarray, count: int, sep: int, n: int, most: int) -> int:
    """Greedily append to ``keep[:count]`` the indices of ``idx`` (in order) more than
    ``sep`` samples (cyclic) from every kept one, up to ``most``; returns the count."""
    for i in idx:
        if count >= most:
            break
        ok = True
        for q in range(count):
            d = abs(i - keep[q])
            if min(d, n - d) <= sep:
                ok = False
                break
        if ok:
            keep[count] = i
            count += 1
    return count


@njit
def _fit_circles_kernel(points: np.ndarray, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Kasa circle fits of (K, L, 2) point sets: centres (K, 2), radii (K,)."""
    k_count, length = wt.shape
    centres = np.empty((k_count, 2))
    radii = np.empty(k_count)
    for q in range(k_count):
        sw = 0.0
        mx = 0.0
        my = 0.0
        for t in range(length):
            sw += wt[q, t]
            mx += wt[q, t] * points[q, t, 0]
            my += wt[q, t] * points[q, t, 1]
        sw = max(sw, 1e-12)
        mx /= sw
        my /= sw
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        rx = 0.0
        ry = 0.0
        zz = 0.0
        for t in range(length):
            qx = points[q, t, 0] - mx
            qy = points[q, t, 1] - my
            z = qx * qx + qy * qy
            wx = wt[q, t] * qx
            wy = wt[q, t] * qy
            sxx += wx * qx
            syy += wy * qy
            sxy += wx * qy
            rx += wx * z
            ry += wy * z
            zz += wt[q, t] * z
        sxx += 1e-9
        syy += 1e-9
        det = sxx * syy - sxy * sxy
        if abs(det) < 1e-18:
            det = 1e-18
        a = (syy * rx - sxy * ry) / det
        b = (sxx * ry - sxy * rx) / det
        cx, cy = 0.5 * a, 0.5 * b
        radii[q] = np.sqrt(max(zz / sw + (cx * cx + cy * cy), 0.0))
        centres[q, 0] = cx + mx
        centres[q, 1] = cy + my
    return centres, radii


def fit_circles(
    points: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic (Kasa) circle fit of K point sets at once.

    In centred coordinates, x^2 + y^2 = A x + B y + C: the weighted normal equations
    decouple (sum w qx = sum w qy = 0) into a 2x2 system for (A, B) and C = mean z.
    Compiled (`_fit_circles_kernel`).

    Args:
        points: (K, L, 2) [px].
        weights: (K, L) non-negative weights (0 leaves a point out); all 1 when None.
    Returns:
        centres (K, 2) and radii (K,) [px].
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    wt = (
        np.ones(pts.shape[:2])
        if weights is None
        else np.ascontiguousarray(np.broadcast_to(weights, pts.shape[:2]), dtype=np.float64)
    )
    return _fit_circles_kernel(pts, wt)


@njit
def _tip_geometry(
    p: np.ndarray,
    sel: np.ndarray,
    r: float,
    step: float,
    half_arc: float,
    h: int,
    ka: int,
    axis_arc: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Circle fits, apexes and axis directions of the tips at contour samples ``sel``.

    A first fit on the arc within +-max(r, 2) samples of each tip, then one on
    +-``half_arc`` times its own fitted radius (at most ``h`` samples); the finger axis
    runs from the midpoint of the samples ``ka`` before and after the tip to the tip, and
    (``axis``) from the midpoint of the samples ``axis_arc`` fitted radii of arc before
    and after it to the circle centre.
    Returns centres (K, 2), radii (K,), apexes (K, 2), directions (K, 2), axes (K, 2).
    """
    n = len(p)
    k_count = len(sel)
    length = 2 * h + 1
    pts = np.empty((k_count, length, 2))
    wt = np.empty((k_count, length))
    first = max(r, 2.0)
    for q in range(k_count):
        for t in range(length):
            j = (sel[q] + t - h) % n
            pts[q, t, 0] = p[j, 0]
            pts[q, t, 1] = p[j, 1]
            wt[q, t] = 1.0 if abs(t - h) <= first else 0.0
    centre, radius = _fit_circles_kernel(pts, wt)
    for q in range(k_count):
        half = min(max(half_arc * radius[q] / step, 2.0), float(h))
        for t in range(length):
            wt[q, t] = 1.0 if abs(t - h) <= half else 0.0
    centre, radius = _fit_circles_kernel(pts, wt)
    apex = np.empty((k_count, 2))
    direction = np.empty((k_count, 2))
    axis = np.empty((k_count, 2))
    for q in range(k_count):
        i = sel[q]
        lo = (i - ka) % n
        hi = (i + ka) % n
        dx = p[i, 0] - 0.5 * (p[lo, 0] + p[hi, 0])
        dy = p[i, 1] - 0.5 * (p[lo, 1] + p[hi, 1])
        nrm = max(np.sqrt(dx * dx + dy * dy), 1e-12)
        direction[q, 0] = dx / nrm
        direction[q, 1] = dy / nrm
        apex[q, 0] = centre[q, 0] + radius[q] * direction[q, 0]
        apex[q, 1] = centre[q, 1] + radius[q] * direction[q, 1]
        # a circle fit gone flat (a huge radius) reaches no further than a quarter round
        kc = ka
        if np.isfinite(radius[q]):
            kc = max(min(int(np.rint(min(axis_arc * radius[q] / step, 1e6))), n // 4), 2)
        lo = (i - kc) % n
        hi = (i + kc) % n
        dx = centre[q, 0] - 0.5 * (p[lo, 0] + p[hi, 0])
        dy = centre[q, 1] - 0.5 * (p[lo, 1] + p[hi, 1])
        nrm = np.sqrt(dx * dx + dy * dy)
        if nrm > 1e-9 and np.isfinite(nrm):
            axis[q, 0] = dx / nrm
            axis[q, 1] = dy / nrm
        else:
            axis[q, 0] = direction[q, 0]
            axis[q, 1] = direction[q, 1]
    return centre, radius, apex, direction, axis


def detect_fingertips(
    contour: ArrayLike,
    tip_radius_px: float,
    step: float = 1.0,
    config: FingertipConfig | None = None,
) -> TipCandidates:
    """Fingertip candidates of a hand contour, best `max_tips`, returned in contour order.

    Peaks of the combined k-curvature at least ``min_separation`` r apart are kept
    greedily, best first; fingers that touch their neighbours have shallow valleys (the
    largest scale then spans two fingers), so when fewer than ``max_tips`` are found a
    second pass accepts tips sharp at their best scale (stricter threshold, closer
    spacing). Each tip is refined by circle fits on its cap arc, centred on the
    curvature maximum: a first fit on +-r, then one on +-``fit_half_arc`` times the tip's
    own fitted radius (thin fingers have a shorter cap arc than r suggests).

    Args:
        contour: (N, 2) [px] positively oriented, arc spacing ``step`` px.
        tip_radius_px: expected radius of a fingertip in the image [px].
        step: arc spacing of the contour [px].
        config: detector settings.
    """
    cfg = config or FingertipConfig()
    p = np.ascontiguousarray(contour, dtype=np.float64)
    n = len(p)
    r = max(float(tip_radius_px), 1.0) / step  # radius in samples
    ks = np.unique(np.maximum(np.round(np.asarray(cfg.scales) * r), 2).astype(np.int64))
    if n < 4 * int(ks.max()) + 4:
        return TipCandidates.empty()
    cos, cross = _per_scale_kernel(p, ks % n)
    sharp, convex = _combine_kernel(cos, cross, cfg.combine == "min")
    score = np.where(convex, sharp, -2.0)
    sep = max(int(np.rint(cfg.min_separation * r)), 3)
    keep = np.empty(cfg.max_tips, np.int64)
    count = _keep_apart(
        _peaks_by_score(score, sep, cfg.min_sharpness), keep, 0, sep, n, cfg.max_tips
    )
    if count < cfg.max_tips and cfg.touching_sharpness is not None:
        sharp2, _ = _combine_kernel(cos, cross, False)
        sep2 = max(int(np.rint(cfg.touching_separation * r)), 3)
        first = count
        count = _keep_apart(
            _peaks_by_score(sharp2, sep2, cfg.touching_sharpness),
            keep,
            count,
            sep2,
            n,
            cfg.max_tips,
        )
        added = keep[first:count]
        sharp[added] = sharp2[added]
    if count == 0:
        return TipCandidates.empty()
    sel = np.sort(keep[:count])
    h = max(int(np.rint(cfg.fit_half_arc * r * 1.6)), 3)
    ka = max(int(np.rint(cfg.axis_scale * r)), h + 1)
    centre, radius, apex, d, axis = _tip_geometry(
        p, sel, r, step, cfg.fit_half_arc, h, ka, cfg.axis_arc
    )
    return TipCandidates(sel, sharp[sel], centre, radius, apex, d, axis)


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
    i = [int(v) for v in np.asarray(index).reshape(-1).tolist()]
    if len(i) != 5:
        return None
    # five numbers: plain Python is several times faster than numpy calls here
    g = [(i[(q + 1) % 5] - i[q]) % n for q in range(5)]
    big = g.index(max(g))  # gap from tip `big` to tip `big+1` (first maximum, as argmax)
    seq = [(big + 1 + q) % 5 for q in range(5)]  # starts right after the big gap
    # seq[0] and seq[4] bound the big gap; gap(seq0->seq1) vs gap(seq3->seq4)
    first = g[seq[0]]
    last = g[seq[3]]
    return np.array(seq if first > last else seq[::-1], dtype=np.int64)
