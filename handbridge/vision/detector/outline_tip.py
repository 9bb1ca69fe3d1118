"""A filled tip moved onto its own finger's triangulated outline.

On a frame without an accepted fit, a tip the contour does not report and whose cap is
not measured (`tip_cap`) takes the detector's value. Where the hand's triangulated
contour has points of the tip's own finger near the detected tip (within
``FusionConfig.refine_radius``), the tip moves to the most distal of them along the
detected finger (the silhouette's outline is more precise than the detector).
"""

from __future__ import annotations

import numpy as np


def outline_tips(
    tips: np.ndarray,
    dip: np.ndarray,
    contour3d: np.ndarray,
    radius: float,
    which: np.ndarray,
) -> np.ndarray:
    """The ``which`` (5,) bool tips moved onto their fingers' outline.

    Args:
        tips: (5, 3) [m] the detected tips (moved to the distal points, `tip_offset`).
        dip: (5, 3) [m] the detected DIPs (their fingers' distal segments run to ``tips``).
        contour3d: (M, 3) [m] the triangulated contour (left camera frame).
        radius: [m] only outline points within this distance of a tip.
        which: (5,) bool the tips to move.

    Returns:
        (5, 3) [m] the tips, those with an outline point of their own finger (nearer its
        distal segment than any other's) within ``radius`` moved to the most distal one.
    """
    value = np.array(tips, dtype=np.float64)
    finger = tips - dip
    finger /= np.maximum(np.linalg.norm(finger, axis=1, keepdims=True), 1e-9)
    for i in np.flatnonzero(which):
        near = contour3d[np.linalg.norm(contour3d - tips[i], axis=1) <= radius]
        if len(near):
            # only points nearer this finger's distal segment than any other's
            # (a neighbouring finger's outline lies within the radius too)
            own = np.argmin(segment_distances(near, dip, tips), axis=1) == i
            if own.any():
                value[i] = near[own][np.argmax(near[own] @ finger[i])]
    return value


def segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, K) distances [m] of (N, 3) points to the K segments a[k] -> b[k] (NaN: inf)."""
    ab = b - a  # (K, 3)
    ap = points[:, None, :] - a[None]  # (N, K, 3)
    s = np.clip(
        np.einsum("nkj,kj->nk", ap, ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-12), 0, 1
    )
    d = np.linalg.norm(ap - s[..., None] * ab[None], axis=2)
    return np.asarray(np.nan_to_num(d, nan=np.inf))
