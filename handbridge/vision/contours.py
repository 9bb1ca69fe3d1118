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

from handbridge.errors import VisionError
from handbridge.jit import njit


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
    mask = np.asarray(mask)
    if mask.dtype == np.bool_ and mask.flags.c_contiguous:
        m = mask.view(np.uint8)  # the same 0/1 bytes, no copy (findContours only reads)
    else:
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
    p = np.ascontiguousarray(points, dtype=np.float64)
    if len(p) < 3:
        return p.copy()
    return _resample_kernel(p, 0, float(step))


def resample_count_closed(points: ArrayLike, count: int) -> np.ndarray:
    """``count`` points at equal arc length along a closed polyline, from its first point.

    Args:
        points: (N, 2) [px] closed polyline (N >= 2, consecutive points distinct).
        count: output points (>= 1).
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    if len(p) < 2 or count < 1:
        raise VisionError(
            f"resampling needs >= 2 points and count >= 1, got {len(p)} points, count {count}"
        )
    return _resample_kernel(p, int(count), 0.0)


@njit
def _resample_kernel(p: np.ndarray, count: int, step: float) -> np.ndarray:
    """Equal-arc-length samples of a closed polyline (N, 2) [px], from its first point:
    ``count`` of them, or (count <= 0) about one every ``step`` px (at least 3)."""
    n = len(p)
    q = np.empty((n + 1, 2))
    q[:n] = p
    q[n] = p[0]
    seg = np.hypot(q[1:, 0] - q[:-1, 0], q[1:, 1] - q[:-1, 1])
    s = np.empty(n + 1)
    s[0] = 0.0
    s[1:] = np.cumsum(seg)
    total = s[n]
    m = count if count > 0 else max(int(np.rint(total / step)), 3)
    t = np.arange(m) * (total / m)
    out = np.empty((m, 2))
    out[:, 0] = np.interp(t, s, q[:, 0])
    out[:, 1] = np.interp(t, s, q[:, 1])
    return out


def smooth_closed(points: ArrayLike, sigma: float) -> np.ndarray:
    """Gaussian smoothing of a closed polyline along its index, sigma in samples."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if sigma <= 0 or len(p) < 5:
        return p.copy()
    return _smooth_kernel(p, float(sigma))


@njit
def _smooth_kernel(p: np.ndarray, sigma: float) -> np.ndarray:
    """Closed-polyline Gaussian smoothing (N >= 5 points, sigma > 0 [samples]); the
    kernel is cut at 3 sigma (and at half the length)."""
    n = len(p)
    r = max(int(np.ceil(3 * sigma)), 1)
    r = min(r, (n - 1) // 2)
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    out = np.empty((n, 2))
    for i in range(n):
        x = 0.0
        y = 0.0
        for o in range(-r, r + 1):
            j = i + o
            j = j + n if j < 0 else (j - n if j >= n else j)
            x += k[o + r] * p[j, 0]
            y += k[o + r] * p[j, 1]
        out[i, 0] = x
        out[i, 1] = y
    return out


def normals(points: ArrayLike) -> np.ndarray:
    """(N, 2) unit outward normals of a positively oriented closed polyline."""
    return _normals_kernel(np.ascontiguousarray(points, dtype=np.float64))


@njit
def _normals_kernel(p: np.ndarray) -> np.ndarray:
    """Unit outward normals (N, 2) from wrapped central differences: the hand lies on
    the left of the tangent t, so outward is its right, (t_y, -t_x)."""
    n = len(p)
    out = np.empty((n, 2))
    for i in range(n):
        a = i - 1 if i > 0 else n - 1
        b = i + 1 if i + 1 < n else 0
        tx = p[b, 0] - p[a, 0]
        ty = p[b, 1] - p[a, 1]
        nrm = max(np.sqrt(ty * ty + tx * tx), 1e-12)
        out[i, 0] = ty / nrm
        out[i, 1] = -tx / nrm
    return out


@njit
def _subpixel_kernel(
    chain: np.ndarray, step: float, sigma: float, outward: float, u0: float, v0: float
) -> np.ndarray:
    """Boundary-pixel chain (N >= 8, 2) -> resampled every ``step`` px, smoothed
    (``sigma`` [samples]), moved ``outward`` px along the normals, offset by (u0, v0)."""
    c = _resample_kernel(chain, 0, step)
    if sigma > 0 and len(c) >= 5:
        c = _smooth_kernel(c, sigma)
    if outward != 0.0:
        c = c + outward * _normals_kernel(c)
    c[:, 0] += u0
    c[:, 1] += v0
    return c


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
    return _subpixel_kernel(
        c, float(step), float(sigma) / float(step), float(outward), offset[0], offset[1]
    )
