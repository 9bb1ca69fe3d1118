"""Palm pose from 3D measurements: triangulated palm rim, fingertips and hand geometry.

The thesis never estimated the palm orientation; this module does, from what stereo
silhouettes give. The hand frame is that of `HandPose` (origin at the wrist, +z toward
the middle-finger MCP, +y from the little-finger side toward the index side,
x = y cross z):

- **y** comes from the fingertips of index..little: fingers flex in planes nearly
  normal to y, so flexion moves a tip in x and z but hardly in y, and the line through
  the four tips (ordered little -> index) keeps the direction of the knuckle line
  whatever the grasp.
- **x** is, among the directions normal to y, the one along which the triangulated palm
  rim (the part of the hand contour on the palm, fingers cut away) spreads least: the
  palm is thin along x and long along z, whether it is seen face-on or edge-on.
- **z** = x cross y, its sign chosen so that the fingers lie on the +z side of the palm
  (ties broken by the previous frame).
- The origin follows from the rim's centroid and its position in the hand frame, a
  constant of the hand geometry (`PalmConfig.rim_centroid`, in hand lengths).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError


@dataclass(frozen=True)
class PalmConfig:
    """Hand geometry used by the palm estimator.

    Attributes:
        rim_centroid: (3,) centroid of the palm rim in the hand frame, in units of the
            hand length (x, y, z). Measured once on renders of an open hand facing the
            cameras (the ``waving`` sequence, 10 frames): the mean offset between the
            rim centroid and the true wrist, expressed in the true hand frame.
        contour_centroid: (3,) centroid of the whole hand contour in the hand frame, in
            hand lengths (used by the coarse frame when the palm cannot be measured).
        wrist_edge: z of the rim's wrist end (3rd percentile of the rim along z) in the
            hand frame, in hand lengths (measured like rim_centroid: the palm solid reaches
            below the wrist keypoint); None places the wrist from the centroid only.
        min_rim_points: fewest rim points for an orientation measurement.
        min_tip_spread: least index-little tip distance [m] to measure y from the tips.
    """

    rim_centroid: tuple[float, float, float] = (0.025, -0.034, 0.184)
    contour_centroid: tuple[float, float, float] = (0.0, 0.0, 0.5)
    wrist_edge: float | None = -0.088
    min_rim_points: int = 20
    min_tip_spread: float = 0.025

    def __post_init__(self) -> None:
        if len(self.rim_centroid) != 3 or not np.all(np.isfinite(self.rim_centroid)):
            raise ConfigError(
                f"palm rim_centroid must be 3 finite numbers, got {self.rim_centroid}"
            )
        if self.min_rim_points < 3 or self.min_tip_spread <= 0:
            raise ConfigError("palm min_rim_points >= 3 and min_tip_spread > 0 needed")


class PalmEstimate(NamedTuple):
    """Result of `estimate_palm`.

    Attributes:
        pose: (4, 4) hand_to_camera; NaN when not measured.
        confidence: in [0, 1].
        valid: whether the orientation was measured (not only predicted).
    """

    pose: np.ndarray
    confidence: float
    valid: bool


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.sqrt(v @ v)), 1e-12)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _median(a: np.ndarray) -> np.ndarray:
    """Median along axis 0 (as np.median, with less overhead for small arrays)."""
    n = len(a)
    h = n // 2
    if n % 2:
        return np.partition(a, h, axis=0)[h]
    part = np.partition(a, (h - 1, h), axis=0)
    return 0.5 * (part[h - 1] + part[h])


def _percentile(a: np.ndarray, q: float) -> float:
    """The ``q``-th percentile of a 1-D array, linear interpolation (np.percentile's
    default), with less overhead for small arrays."""
    pos = q / 100.0 * (len(a) - 1)
    lo = int(np.floor(pos))
    hi = min(lo + 1, len(a) - 1)
    part = np.partition(a, (lo, hi))
    frac = pos - lo
    return float(part[lo] + (part[hi] - part[lo]) * frac)


def _plane_basis(n: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal basis of the plane normal to the unit vector ``n``."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    b1 = _unit(_cross(n, e))
    return np.column_stack([b1, _cross(n, b1)])


def _minor_axis(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending, (2,)) of a symmetric 2x2 matrix and the unit eigenvector
    of the smaller one (closed form)."""
    a, b, c = float(m[0, 0]), float(0.5 * (m[0, 1] + m[1, 0])), float(m[1, 1])
    half = 0.5 * (a + c)
    disc = float(np.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0)))
    theta = 0.5 * float(np.arctan2(2.0 * b, a - c)) + 0.5 * np.pi  # minor axis angle
    return np.array([half - disc, half + disc]), np.array([np.cos(theta), np.sin(theta)])


def knuckle_direction(tips: np.ndarray, known: np.ndarray) -> np.ndarray | None:
    """Unit y from the non-thumb tips (FINGERS order rows 1..4), or None.

    A least-squares line through the known tips with their finger order as the
    parameter (index = +1.5 ... little = -1.5).
    """
    k = known[1:5]
    if k.sum() < 2:
        return None
    p = tips[1:5][k]
    s = np.array([1.5, 0.5, -0.5, -1.5])[k]
    s = s - s.mean()
    if float(s @ s) <= 0:
        return None
    d = (s[:, None] * (p - p.mean(axis=0))).sum(axis=0) / float(s @ s)
    if not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-6:
        return None
    return _unit(d)


def estimate_palm(
    tips: ArrayLike,
    tips_known: ArrayLike,
    rim: ArrayLike,
    hand_length: float,
    previous: np.ndarray | None = None,
    config: PalmConfig | None = None,
    tip_line: ArrayLike | None = None,
) -> PalmEstimate:
    """The palm pose from fingertips and the triangulated palm rim.

    Args:
        tips: (5, 3) [m] fingertips in the camera frame, FINGERS order (NaN unknown).
        tips_known: (5,) bool, rows of ``tips`` that may be used (measured or predicted).
        rim: (K, 3) [m] triangulated palm-rim points.
        hand_length: [m] of the tracked hand.
        previous: (4, 4) last palm pose, for the sign of z and as a fallback.
        config: geometry.
        tip_line: (3,) the direction `knuckle_direction` gives for the model's own tips
            in the hand frame (open hand); its tilt out of y is removed from the
            measured direction. None keeps the measured direction.
    """
    cfg = config or PalmConfig()
    t = np.asarray(tips, dtype=np.float64)
    known = np.asarray(tips_known, dtype=bool) & np.isfinite(t).all(axis=1)
    r = np.asarray(rim, dtype=np.float64).reshape(-1, 3)
    r = r[np.isfinite(r).all(axis=1)]
    nan = np.full((4, 4), np.nan)
    if len(r) < cfg.min_rim_points:
        return PalmEstimate(nan, 0.0, False)
    y = knuckle_direction(t, known)
    if y is None:
        return PalmEstimate(nan, 0.0, False)
    centre = _median(r)
    # robust: drop rim points far from the centre (mismatches)
    q = r - centre
    dist = np.sqrt(np.einsum("nd,nd->n", q, q))
    r = r[dist <= max(3.0 * float(_median(dist)), 1e-3)]
    centre = r.mean(axis=0)
    confidence = 1.0
    if known[1] and known[4] and np.linalg.norm(t[1] - t[4]) < cfg.min_tip_spread:
        confidence = 0.5
    q = r - centre
    cov = q.T @ q / len(q)
    # least-spread direction of the rim in the plane normal to y; then undo the tilt of
    # the tip line (fingers differ in length) with the model's tip line, and repeat
    u = y
    for _ in range(2):
        basis = _plane_basis(y)  # (3, 2) orthonormal, normal to y
        w, v0 = _minor_axis(basis.T @ cov @ basis)
        x = _unit(basis @ v0)
        if tip_line is None:
            break
        d0 = np.asarray(tip_line, dtype=np.float64)
        phi = float(np.arctan2(d0[2], d0[1]))
        up = _unit(u - x * float(u @ x))
        # orient x so that z = x cross y points toward the fingers before the correction
        z0 = _cross(x, up)
        fingers0 = t[1:5][known[1:5]]
        if len(fingers0) and float(np.mean((fingers0 - centre) @ z0)) < 0:
            x = -x
        y = _unit(np.cos(phi) * up - np.sin(phi) * _cross(x, up))
    elong = float(np.sqrt(max(w[1], 0.0) / max(w[0], 1e-12)))
    if elong < 1.3:
        confidence *= 0.5
    z = _cross(x, y)
    # the fingers lie on the +z side of the rim centre
    fingers = t[1:5][known[1:5]]
    score = float(np.mean((fingers - centre) @ z)) if len(fingers) else 0.0
    if previous is not None and np.isfinite(previous).all() and abs(score) < 0.01:
        score = float(previous[:3, 2] @ z)
    if score < 0:
        x, z = -x, -z
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    pose[:3, 3] = centre - pose[:3, :3] @ (np.asarray(cfg.rim_centroid) * hand_length)
    if cfg.wrist_edge is not None:
        # along z, the wrist end of the rim is a better anchor than its centroid: curled
        # fingers and the thumb move the centroid, not the wrist edge
        zr = (r - pose[:3, 3]) @ z
        edge = _percentile(zr, 3.0)
        pose[:3, 3] += z * (edge - cfg.wrist_edge * hand_length)
    return PalmEstimate(pose, confidence, True)


class CoarseFrame(NamedTuple):
    """A first hand frame from the whole triangulated contour (see `coarse_frame`).

    Attributes:
        rotation: (3, 3) columns x, y, z of the hand frame in the camera frame.
        centre: (3,) [m] centroid of the contour points.
        thumb: index into the given tips of the thumb, or -1 when none stands out.
    """

    rotation: np.ndarray
    centre: np.ndarray
    thumb: int


def coarse_frame(
    contour3d: ArrayLike, tips: ArrayLike, side: str, hand_length: float
) -> CoarseFrame | None:
    """Hand axes from the 3D contour's principal axes and unordered fingertips.

    The hand is longest along z (wrist to fingers) and thinnest along x (palm normal):
    the contour's first and last principal axes. z points toward the fingertips; the
    thumb, when one tip lies clearly proximal (small z) and to the side of the others,
    marks +y; otherwise the palm is assumed to face the camera (x toward the camera for
    a right hand, away from it for a left one).

    Args:
        contour3d: (M, 3) [m] triangulated hand contour.
        tips: (K, 3) [m] fingertips, unordered (NaN rows ignored).
        side: "right" or "left".
        hand_length: [m].
    """
    c = np.asarray(contour3d, dtype=np.float64).reshape(-1, 3)
    c = c[np.isfinite(c).all(axis=1)]
    t = np.asarray(tips, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(t).all(axis=1)
    if len(c) < 20 or not ok.any():
        return None
    centre = np.median(c, axis=0)
    d = np.linalg.norm(c - centre, axis=1)
    c = c[d <= 3.0 * np.median(d) + 1e-6]
    centre = c.mean(axis=0)
    _w, v = np.linalg.eigh(np.cov((c - centre).T))
    z, x = v[:, 2], v[:, 0]
    tt = t[ok]
    if float(np.mean((tt - centre) @ z)) < 0:
        z = -z
    y = _cross(z, x)
    thumb = -1
    if len(tt) >= 2:
        along = (tt - centre) @ z
        across = (tt - centre) @ y
        k = int(np.argmin(along))
        rest = np.delete(np.arange(len(tt)), k)
        gap = float(along[rest].min() - along[k])
        if gap > 0.15 * hand_length:
            thumb = int(np.flatnonzero(ok)[k])
            if across[k] < float(np.mean(across[rest])):
                y = -y
    if thumb < 0:
        # palm toward the camera: the palm (volar) normal points to the camera centre
        volar = _cross(y, z) * (1.0 if side == "right" else -1.0)
        if float(volar @ (-centre)) < 0:
            y = -y
    x = _cross(y, z)
    return CoarseFrame(np.column_stack([x, y, z]), centre, thumb)


def identify_by_frame(tips: ArrayLike, frame: CoarseFrame, base_y: ArrayLike) -> np.ndarray:
    """Finger identities of unordered tips from their y coordinate in a hand frame.

    Fingers flex in planes normal to the hand's y axis, so a tip's y is close to its
    finger base's. The thumb (if `frame.thumb` >= 0) is fixed; the other tips are given
    the order-preserving choice of fingers (index..little) whose base y values, shifted
    by the best common offset, fit the tips' y best.

    Args:
        tips: (K, 3) [m]; base_y: (5,) [m] the base (MCP) y of each finger, FINGERS order.
    Returns:
        (K,) finger index 0..4 per tip, or -1.
    """
    from itertools import combinations

    t = np.asarray(tips, dtype=np.float64).reshape(-1, 3)
    by = np.asarray(base_y, dtype=np.float64)
    out = np.full(len(t), -1)
    ok = np.array(np.isfinite(t).all(axis=1), dtype=bool)
    if frame.thumb >= 0:
        out[frame.thumb] = 0
        ok[frame.thumb] = False
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return out
    idx = idx[:4]
    y = (t[idx] - frame.centre) @ frame.rotation[:, 1]
    order = np.argsort(-y)  # index side (+y) first
    ys = y[order]
    best, best_cost = None, np.inf
    for combo in combinations(range(1, 5), len(ys)):
        b = by[list(combo)]
        # common offset, pulled toward 0 (the contour centre lies near the middle finger)
        off = float(np.sum(ys - b) / (len(ys) + 1))
        cost = float(np.sum((ys - b - off) ** 2) + off**2)
        if cost < best_cost:
            best, best_cost = combo, cost
    if best is not None:
        out[idx[order]] = np.asarray(best)
    return out
