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
            hand length (x, y, z); from the hand model's palm outline (calibrated on
            synthetic renders of the ``random`` sequence, never on evaluated ones).
        min_rim_points: fewest rim points for an orientation measurement.
        min_tip_spread: least index-little tip distance [m] to measure y from the tips.
    """

    rim_centroid: tuple[float, float, float] = (0.0, -0.02, 0.25)
    min_rim_points: int = 20
    min_tip_spread: float = 0.025

    def __post_init__(self) -> None:
        if len(self.rim_centroid) != 3 or not np.all(np.isfinite(self.rim_centroid)):
            raise ConfigError(f"palm rim_centroid must be 3 finite numbers, got {self.rim_centroid}")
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
    return v / max(float(np.linalg.norm(v)), 1e-12)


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
) -> PalmEstimate:
    """The palm pose from fingertips and the triangulated palm rim.

    Args:
        tips: (5, 3) [m] fingertips in the camera frame, FINGERS order (NaN unknown).
        tips_known: (5,) bool, rows of ``tips`` that may be used (measured or predicted).
        rim: (K, 3) [m] triangulated palm-rim points.
        hand_length: [m] of the tracked hand.
        previous: (4, 4) last palm pose, for the sign of z and as a fallback.
        config: geometry.
    """
    cfg = config or PalmConfig()
    t = np.asarray(tips, dtype=np.float64)
    known = np.asarray(tips_known, dtype=bool) & np.isfinite(t).all(axis=1)
    r = np.asarray(rim, dtype=np.float64).reshape(-1, 3)
    r = r[np.isfinite(r).all(axis=1)]
    nan = np.full((4, 4), np.nan)
    if len(r) < cfg.min_rim_points:
        return PalmEstimate(nan, 0.0, False)
    centre = np.median(r, axis=0)
    # robust: drop rim points far from the centre (mismatches)
    dist = np.linalg.norm(r - centre, axis=1)
    r = r[dist <= max(3.0 * np.median(dist), 1e-3)]
    centre = r.mean(axis=0)
    y = knuckle_direction(t, known)
    confidence = 1.0
    if y is not None and known[1] and known[4]:
        if np.linalg.norm(t[1] - t[4]) < cfg.min_tip_spread:
            confidence = 0.5
    q = r - centre
    cov = q.T @ q / len(q)
    if y is None:
        if previous is not None and np.isfinite(previous).all():
            y = previous[:3, 1].copy()
            confidence = 0.3
        else:
            return PalmEstimate(nan, 0.0, False)
    # least-spread direction of the rim in the plane normal to y
    basis = np.linalg.svd(np.eye(3) - np.outer(y, y))[0][:, :2]  # (3, 2) orthonormal
    c2 = basis.T @ cov @ basis
    w, v = np.linalg.eigh(c2)
    x = _unit(basis @ v[:, 0])
    elong = float(np.sqrt(max(w[1], 0.0) / max(w[0], 1e-12)))
    if elong < 1.3:
        confidence *= 0.5
    z = np.cross(x, y)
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
    return PalmEstimate(pose, confidence, True)
