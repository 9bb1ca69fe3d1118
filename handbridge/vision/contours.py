"""Hand contours: the outer boundary of a mask, resampled by arc length, sub-pixel.

Contours are closed polylines (N, 2) [px] (u, v) with positive signed area in (u, v)
(the shoelace sum), so that, walking along the contour, the hand lies on the left in the
(u, v) coordinate system; with that orientation a convex corner has a positive cross
product of successive edge vectors. Positions are sub-pixel: the boundary-pixel chain of
OpenCV is smoothed along the contour and moved half a pixel outward, onto the edge
between the last skin pixel and the first background pixel.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike


def signed_area(points: ArrayLike) -> float:
    """Shoelace signed area [px^2] of a closed polyline (N, 2)."""
    p = np.asarray(points, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    return float(
        0.5 * (np.dot(x[:-1], y[1:]) - np.dot(y[:-1], x[1:]) + x[-1] * y[0] - y[-1] * x[0])
    )


def largest_contour(mask: np.ndarray) -> np.ndarray:
    """Boundary-pixel chain (N, 2) float64 [px] of the largest outer contour of a mask.

    Oriented with positive signed area; empty (0, 2) when the mask is empty.
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2))
    c = max(cs, key=len).reshape(-1, 2).astype(np.float64)
    if len(c) >= 3 and signed_area(c) < 0:
        c = c[::-1]
    return c


def resample_closed(points: ArrayLike, step: float) -> np.ndarray:
    """Points every ``step`` px of arc length along a closed polyline (M, 2)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return p.copy()
    q = np.vstack([p, p[:1]])
    seg = np.hypot(*np.diff(q, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    m = max(int(np.rint(total / step)), 3)
    t = np.arange(m) * (total / m)
    return np.column_stack([np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])])


def smooth_closed(points: ArrayLike, sigma: float) -> np.ndarray:
    """Gaussian smoothing of a closed polyline along its index, sigma in samples."""
    p = np.asarray(points, dtype=np.float64)
    if sigma <= 0 or len(p) < 5:
        return p.copy()
    r = max(int(np.ceil(3 * sigma)), 1)
    r = min(r, (len(p) - 1) // 2)
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.vstack([p[-r:], p, p[:r]])
    return np.column_stack(
        [np.convolve(pad[:, 0], k, mode="valid"), np.convolve(pad[:, 1], k, mode="valid")]
    )


def normals(points: ArrayLike) -> np.ndarray:
    """(N, 2) unit outward normals of a positively oriented closed polyline."""
    p = np.asarray(points, dtype=np.float64)
    t = np.empty_like(p)  # central differences, wrapped (np.roll is slow on small arrays)
    t[1:-1] = p[2:] - p[:-2]
    t[0] = p[1] - p[-1]
    t[-1] = p[0] - p[-2]
    n = np.column_stack([t[:, 1], -t[:, 0]])  # hand on the left -> outward is right of t
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def extract_contour(
    mask: np.ndarray,
    offset: tuple[float, float] = (0.0, 0.0),
    step: float = 1.0,
    sigma: float = 1.0,
    outward: float = 0.5,
) -> np.ndarray:
    """The sub-pixel outer contour of the largest region of ``mask``.

    Args:
        mask: (h, w) bool/uint8 mask (possibly a region of interest of a larger image).
        offset: (u0, v0) [px] of the mask's top-left pixel in the full image.
        step: arc-length spacing of the output points [px].
        sigma: smoothing along the contour [px of arc length].
        outward: shift along the outward normal [px] (0.5 puts the boundary-pixel chain
            on the pixel edge).
    Returns:
        (N, 2) [px] contour in full-image coordinates, positive signed area; (0, 2) if
        the mask is empty.
    """
    c = largest_contour(mask)
    if len(c) < 8:
        return np.zeros((0, 2))
    c = resample_closed(c, step)
    c = smooth_closed(c, sigma / step)
    if outward:
        c = c + outward * normals(c)
    c[:, 0] += offset[0]
    c[:, 1] += offset[1]
    return c
