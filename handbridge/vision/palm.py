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
from handbridge.jit import njit


@dataclass(frozen=True)
class PalmConfig:
    """Hand geometry used by the palm estimator."""

    rim_centroid: tuple[float, float, float] = (0.025, -0.034, 0.184)
    """(3,) centroid of the palm rim in the hand frame, in units of the hand length (x, y, z).
    Measured once on renders of an open hand facing the cameras (the ``waving`` sequence, 10
    frames): the mean offset between the rim centroid and the true wrist, expressed in the true
    hand frame."""
    contour_centroid: tuple[float, float, float] = (0.0, 0.0, 0.5)
    """(3,) centroid of the whole hand contour in the hand frame, in hand lengths (used by the
    coarse frame when the palm cannot be measured)."""
    wrist_edge: float | None = -0.088
    """Z of the rim's wrist end (3rd percentile of the rim along z) in the hand frame, in hand
    lengths (measured like rim_centroid: the palm solid reaches below the wrist keypoint); None
    places the wrist from the centroid only."""
    min_rim_points: int = 20
    """Fewest rim points for an orientation measurement."""
    min_tip_spread: float = 0.025
    """Least index-little tip distance [m] to measure y from the tips."""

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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def knuckle_direction(tips: np.ndarray, known: np.ndarray) -> np.ndarray | None:
    """Unit y from the non-thumb tips (FINGERS order rows 1..4), or None.

    A least-squares line through the known tips with their finger order as the
    parameter (index = +1.5 ... little = -1.5).
    """
    t = np.ascontiguousarray(tips, dtype=np.float64).reshape(5, 3)
    d = _knuckle_kernel(t, np.ascontiguousarray(known, dtype=np.bool_).reshape(5))
    return d if np.isfinite(d).all() else None


@njit
def _dot3(a: np.ndarray, b: np.ndarray) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit
def _unit3(v: np.ndarray) -> np.ndarray:
    return v / max(np.sqrt(_dot3(v, v)), 1e-12)


@njit
def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit
def _knuckle_kernel(tips: np.ndarray, known: np.ndarray) -> np.ndarray:
    """`knuckle_direction` compiled: the unit direction, or NaN (3,) when undefined."""
    nan = np.full(3, np.nan)
    order = np.array([1.5, 0.5, -0.5, -1.5])
    cnt = 0
    s_mean = 0.0
    p_mean = np.zeros(3)
    for f in range(4):
        if known[f + 1]:
            cnt += 1
            s_mean += order[f]
            p_mean += tips[f + 1]
    if cnt < 2:
        return nan
    s_mean /= cnt
    p_mean /= cnt
    ss = 0.0
    d = np.zeros(3)
    for f in range(4):
        if known[f + 1]:
            sc = order[f] - s_mean
            ss += sc * sc
            d += sc * (tips[f + 1] - p_mean)
    if ss <= 0:
        return nan
    d /= ss
    if not (np.isfinite(d[0]) and np.isfinite(d[1]) and np.isfinite(d[2])):
        return nan
    if np.sqrt(_dot3(d, d)) < 1e-6:
        return nan
    return _unit3(d)


@njit
def _median_rows(a: np.ndarray) -> np.ndarray:
    """Per-column median (3,) of (K, 3) rows (K >= 1)."""
    n = len(a)
    h = n // 2
    out = np.empty(3)
    for c in range(3):
        col = np.sort(a[:, c].copy())
        out[c] = col[h] if n % 2 else 0.5 * (col[h - 1] + col[h])
    return out


@njit
def _percentile_sorted(v: np.ndarray, q: float) -> float:
    """The ``q``-th percentile of a 1-D array, linear interpolation (np.percentile's)."""
    a = np.sort(v)
    pos = q / 100.0 * (len(a) - 1)
    lo = int(np.floor(pos))
    hi = min(lo + 1, len(a) - 1)
    return a[lo] + (a[hi] - a[lo]) * (pos - lo)


@njit
def _palm_kernel(
    t: np.ndarray,
    known: np.ndarray,
    rim: np.ndarray,
    hand_length: float,
    previous: np.ndarray,
    rim_centroid: np.ndarray,
    wrist_edge: float,
    min_rim_points: int,
    min_tip_spread: float,
    tip_line: np.ndarray,
) -> tuple[np.ndarray, float, bool]:
    """`estimate_palm` compiled; NaN ``previous`` / ``tip_line`` / ``wrist_edge`` mean
    none. Rows of ``t`` not finite must be cleared from ``known`` by the caller."""
    nan_pose = np.full((4, 4), np.nan)
    keep = np.empty(len(rim), np.bool_)
    for i in range(len(rim)):
        keep[i] = np.isfinite(rim[i, 0]) and np.isfinite(rim[i, 1]) and np.isfinite(rim[i, 2])
    r = rim[keep]
    if len(r) < min_rim_points:
        return nan_pose, 0.0, False
    y = _knuckle_kernel(t, known)
    if not np.isfinite(y[0]):
        return nan_pose, 0.0, False
    centre = _median_rows(r)
    dist = np.empty(len(r))
    for i in range(len(r)):
        q = r[i] - centre
        dist[i] = np.sqrt(_dot3(q, q))
    # robust: drop rim points far from the centre (mismatches)
    r = r[dist <= max(3.0 * np.median(dist), 1e-3)]
    centre = np.zeros(3)
    for i in range(len(r)):
        centre += r[i]
    centre /= len(r)
    confidence = 1.0
    if known[1] and known[4]:
        dd = t[1] - t[4]
        if np.sqrt(_dot3(dd, dd)) < min_tip_spread:
            confidence = 0.5
    cov = np.zeros((3, 3))
    for i in range(len(r)):
        q = r[i] - centre
        for a in range(3):
            for b in range(3):
                cov[a, b] += q[a] * q[b]
    cov /= len(r)
    nf = 0
    for f in range(1, 5):
        nf += known[f]
    u = y.copy()
    x = np.zeros(3)
    w0 = w1 = 0.0
    for _ in range(2):
        # least-spread direction of the rim in the plane normal to y
        e = np.zeros(3)
        e[np.argmin(np.abs(y))] = 1.0
        b1 = _unit3(_cross3(y, e))
        b2 = _cross3(y, b1)
        cb1 = cov @ b1
        cb2 = cov @ b2
        m00, m01, m11 = _dot3(b1, cb1), 0.5 * (_dot3(b1, cb2) + _dot3(b2, cb1)), _dot3(b2, cb2)
        half = 0.5 * (m00 + m11)
        disc = np.sqrt(max(0.25 * (m00 - m11) ** 2 + m01 * m01, 0.0))
        w0, w1 = half - disc, half + disc
        theta = 0.5 * np.arctan2(2.0 * m01, m00 - m11) + 0.5 * np.pi  # minor axis angle
        x = _unit3(b1 * np.cos(theta) + b2 * np.sin(theta))
        if not np.isfinite(tip_line[0]):
            break
        # undo the tilt of the tip line (fingers differ in length) with the model's
        phi = np.arctan2(tip_line[2], tip_line[1])
        up = _unit3(u - x * _dot3(u, x))
        z0 = _cross3(x, up)
        if nf:
            acc = 0.0
            for f in range(1, 5):
                if known[f]:
                    acc += _dot3(t[f] - centre, z0)
            if acc / nf < 0:  # z = x cross y toward the fingers before the correction
                x = -x
        y = _unit3(np.cos(phi) * up - np.sin(phi) * _cross3(x, up))
    elong = np.sqrt(max(w1, 0.0) / max(w0, 1e-12))
    if elong < 1.3:
        confidence *= 0.5
    z = _cross3(x, y)
    # the fingers lie on the +z side of the rim centre
    score = 0.0
    if nf:
        for f in range(1, 5):
            if known[f]:
                score += _dot3(t[f] - centre, z)
        score /= nf
    if np.isfinite(previous).all() and abs(score) < 0.01:
        score = previous[0, 2] * z[0] + previous[1, 2] * z[1] + previous[2, 2] * z[2]
    if score < 0:
        x, z = -x, -z
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    off = rim_centroid * hand_length  # the rim centroid in the hand frame [m]
    pose[:3, 3] = centre - (x * off[0] + y * off[1] + z * off[2])
    if np.isfinite(wrist_edge):
        # along z, the wrist end of the rim is a better anchor than its centroid: curled
        # fingers and the thumb move the centroid, not the wrist edge
        zr = np.empty(len(r))
        for i in range(len(r)):
            zr[i] = _dot3(r[i] - pose[:3, 3], z)
        edge = _percentile_sorted(zr, 3.0)
        pose[:3, 3] += z * (edge - wrist_edge * hand_length)
    return pose, confidence, True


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

    y from the tip line, x the rim's least-spread direction normal to y, z = x cross y
    toward the fingers (see the module docstring); with ``tip_line`` the tilt of the
    model's tip line is removed and x found again. Compiled (`_palm_kernel`).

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
    t = np.ascontiguousarray(tips, dtype=np.float64).reshape(5, 3)
    known = np.asarray(tips_known, dtype=bool).reshape(5) & np.isfinite(t).all(axis=1)
    r = np.ascontiguousarray(rim, dtype=np.float64).reshape(-1, 3)
    prev = np.full((4, 4), np.nan) if previous is None else np.asarray(previous, np.float64)
    line = np.full(3, np.nan) if tip_line is None else np.asarray(tip_line, np.float64)
    edge = np.nan if cfg.wrist_edge is None else float(cfg.wrist_edge)
    pose, conf, valid = _palm_kernel(
        t,
        np.ascontiguousarray(known),
        r,
        float(hand_length),
        np.ascontiguousarray(prev, dtype=np.float64).reshape(4, 4),
        np.asarray(cfg.rim_centroid, dtype=np.float64),
        edge,
        int(cfg.min_rim_points),
        float(cfg.min_tip_spread),
        np.ascontiguousarray(line, dtype=np.float64).reshape(3),
    )
    return PalmEstimate(pose, float(conf), bool(valid))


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
