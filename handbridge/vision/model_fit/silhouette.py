"""A view's hand silhouette as the fit sees it: the mask's signed distance transform
(optionally at half resolution) and the sub-sampled contour, with pixels that may hide
the hand (an object) counted as inside and their edge left out of the contour.

`sample_sdf` is the numpy sampler; `_sdf_at` its compiled twin for the residual kernel.
Units: pixels.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import VisionError
from handbridge.jit import njit


class Silhouette(NamedTuple):
    """One view's hand silhouette prepared for the fit.

    Attributes:
        sdf: (h, w) [px] signed distance to the mask edge, positive inside, on a grid of
            ``scale`` image pixels per cell covering the ROI.
        origin: (2,) [px] image position (u, v) of the centre of cell (0, 0).
        contour: (C, 2) [px] sub-sampled silhouette contour in image pixels.
        scale: image pixels per grid cell (1: full resolution).
        outline: (N, 2) [px] every contour point off the occluder (the hand's own edge,
            not sub-sampled), or None (not kept).
    """

    sdf: np.ndarray
    origin: np.ndarray
    contour: np.ndarray
    scale: float = 1.0
    outline: np.ndarray | None = None


def off_occluder(
    contour: np.ndarray, origin: ArrayLike, occluder: np.ndarray, margin: int = 3
) -> np.ndarray:
    """(N,) bool: the contour points (N, 2) [px, image] further than ``margin`` [px]
    from every pixel of ``occluder`` (h, w) bool (the region's, top-left pixel at
    ``origin``): the hand's own edge, not an object's. Points outside the region count
    as off it."""
    k = 2 * margin + 1
    near = cv2.dilate(np.ascontiguousarray(occluder).view(np.uint8), np.ones((k, k), np.uint8))
    uv = np.rint(contour - np.asarray(origin, dtype=np.float64).reshape(2)).astype(np.intp)
    h, w = near.shape
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    hit = np.zeros(len(contour), bool)
    hit[ok] = near[uv[ok, 1], uv[ok, 0]] > 0
    return ~hit


def prepare_silhouette(
    mask: ArrayLike,
    origin: ArrayLike,
    contour: ArrayLike,
    samples: int = 64,
    occluder: ArrayLike | None = None,
    occluder_margin: int = 3,
    occluder_pad: int = 24,
    scale: int = 1,
) -> Silhouette:
    """A view's signed distance transform and contour samples.

    Args:
        mask: (h, w) bool hand mask of an image region.
        origin: (u, v) [px] of the region's top-left pixel in the image.
        contour: (N, 2) [px] the hand contour in image pixels (closed, ordered).
        samples: contour points kept (evenly spaced by index).
        occluder: (h, w) bool pixels that may hide the hand (non-skin foreground), or
            None. They count as inside for the signed distance (a model part behind
            them is not pushed out), and contour points within ``occluder_margin`` [px]
            of them are dropped (that edge is the occluder's, not the hand's); at least
            8 contour points are kept. An occluder reaching the region's border is
            continued ``occluder_pad`` [px] beyond that side (the signed distance grid
            grows).
        scale: 1 or 2: the signed distance is computed on a grid of ``scale`` pixels
            per cell (2: the mask is reduced by 2x2 blocks, a block inside when at least
            half of it is, a quarter of the cost; the contour term stays at full
            resolution).
    """
    if scale not in (1, 2):
        raise VisionError(f"silhouette scale must be 1 or 2, got {scale!r}")
    m = np.asarray(mask)
    c = np.asarray(contour, dtype=np.float64)
    if m.ndim != 2 or m.size == 0 or not m.any():
        raise VisionError(f"silhouette mask must be a non-empty 2D mask, got shape {m.shape}")
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 8:
        raise VisionError(f"silhouette contour must be (N >= 8, 2), got {c.shape}")
    o = np.asarray(origin, dtype=np.float64).reshape(2)
    outline = c
    m8: np.ndarray = np.ascontiguousarray(m if m.dtype == bool else m > 0).view(np.uint8)
    if occluder is not None:
        occ = np.asarray(occluder, dtype=bool)
        if occ.shape != m.shape:
            raise VisionError(f"occluder mask {occ.shape} differs from the hand mask {m.shape}")
        occ8 = np.ascontiguousarray(occ).view(np.uint8)
        if cv2.countNonZero(occ8):
            keep = off_occluder(c, o, occ, occluder_margin)
            outline = c[keep]
            if keep.sum() >= 8:
                c = outline
            m8 = cv2.bitwise_or(m8, occ8)
            sides = [occ8[0].any(), occ8[-1].any(), occ8[:, 0].any(), occ8[:, -1].any()]
            if any(sides):
                # an occluder cut by the region's border may hide the hand beyond it:
                # continue it outward (``occluder_pad`` px, on those sides only) so that
                # is not "outside"
                t, b, le, ri = (occluder_pad if x else 0 for x in sides)
                m8 = cv2.bitwise_or(
                    cv2.copyMakeBorder(m8, t, b, le, ri, cv2.BORDER_CONSTANT, value=0),
                    cv2.copyMakeBorder(occ8, t, b, le, ri, cv2.BORDER_REPLICATE),
                )
                o = o - np.array([le, t], dtype=np.float64)
    if scale == 2:
        # 2x2 block counts (0..4); the grid is the mean of the signed distances of the
        # blocks at least half inside and of those more than half inside (no tie bias),
        # in pixels (x2: the mean's 0.5 and the scale cancel exactly)
        o = o + 0.5  # cell (0, 0) covers pixels 0 and 1: its centre is at 0.5
        h, w = m8.shape
        if h % 2 or w % 2:
            m8 = cv2.copyMakeBorder(m8, 0, h % 2, 0, w % 2, cv2.BORDER_CONSTANT, value=0)
        planes = _block_planes(np.ascontiguousarray(m8))
        d = [cv2.distanceTransform(planes[i], cv2.DIST_L2, 5) for i in range(4)]
        sdf = cv2.add(cv2.subtract(d[0], d[1]), cv2.subtract(d[2], d[3]))[1:-1, 1:-1]
    else:
        sdf = _signed_distance(m8 > 0)
    idx = np.linspace(0, len(c), min(samples, len(c)), endpoint=False).astype(int)
    return Silhouette(
        sdf.astype(np.float64), o, np.ascontiguousarray(c[idx]), float(scale), outline
    )


@njit
def _block_planes(m8: np.ndarray) -> np.ndarray:
    """(4, h/2 + 2, w/2 + 2) uint8 masks of the 2x2 blocks of ``m8`` (h, w) uint8 0/1
    (h and w even), with a one-cell border of "outside" around each: at least two
    pixels of the block inside, its complement, at least three inside, its complement
    (the inputs of the distance transforms of `prepare_silhouette` at scale 2)."""
    h, w = m8.shape
    h2, w2 = h // 2, w // 2
    out = np.empty((4, h2 + 2, w2 + 2), np.uint8)
    for k in range(4):
        v = k & 1  # the complements' border is inside (it is outside of the mask)
        out[k, 0, :] = v
        out[k, h2 + 1, :] = v
        out[k, :, 0] = v
        out[k, :, w2 + 1] = v
    for i in range(h2):
        r0 = m8[2 * i]
        r1 = m8[2 * i + 1]
        for j in range(w2):
            n = r0[2 * j] + r0[2 * j + 1] + r1[2 * j] + r1[2 * j + 1]
            a2 = np.uint8(n >= 2)
            a3 = np.uint8(n >= 3)
            out[0, i + 1, j + 1] = a2
            out[1, i + 1, j + 1] = 1 - a2
            out[2, i + 1, j + 1] = a3
            out[3, i + 1, j + 1] = 1 - a3
    return out


def _signed_distance(inside: np.ndarray) -> np.ndarray:
    """(h, w) float32 signed distance [cells] of a bool mask, positive inside; the
    grid's border counts as outside."""
    m8 = cv2.copyMakeBorder(inside.view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    d_in = cv2.distanceTransform(m8, cv2.DIST_L2, 5)
    d_out = cv2.distanceTransform((m8 == 0).view(np.uint8), cv2.DIST_L2, 5)
    return np.asarray(cv2.subtract(d_in, d_out)[1:-1, 1:-1])


def sample_sdf(sil: Silhouette, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of the signed distance [px] at image points ``uv`` (..., 2).

    Outside the region the value continues as (edge value - distance to the region).
    NaN points give a large negative value.
    """
    h, w = sil.sdf.shape
    sc = float(sil.scale)
    p = (uv - sil.origin) / sc
    x = np.nan_to_num(p[..., 0], nan=-1e4)
    y = np.nan_to_num(p[..., 1], nan=-1e4)
    xc = np.clip(x, 0.0, w - 1.001)
    yc = np.clip(y, 0.0, h - 1.001)
    x0 = xc.astype(np.intp)
    y0 = yc.astype(np.intp)
    fx = xc - x0
    fy = yc - y0
    s = sil.sdf
    v = (
        s[y0, x0] * (1 - fx) * (1 - fy)
        + s[y0, x0 + 1] * fx * (1 - fy)
        + s[y0 + 1, x0] * (1 - fx) * fy
        + s[y0 + 1, x0 + 1] * fx * fy
    )
    return np.asarray(v - sc * np.hypot(x - xc, y - yc))


@njit
def _sdf_at(
    sdf: np.ndarray, ox: float, oy: float, sc: float, u: float, v: float
) -> tuple[float, float, float]:
    """Bilinear signed distance [px] at image point (u, v) and its gradient (d/du, d/dv),
    continued outside the region as (edge value - distance to it), as `sample_sdf`
    (grid of ``sc`` pixels per cell, cell (0, 0) centred at (ox, oy))."""
    h, w = sdf.shape
    x = (u - ox) / sc
    y = (v - oy) / sc
    if not (np.isfinite(x) and np.isfinite(y)):
        x = -1e4
        y = -1e4
    xc = min(max(x, 0.0), w - 1.001)
    yc = min(max(y, 0.0), h - 1.001)
    x0 = int(xc)
    y0 = int(yc)
    fx = xc - x0
    fy = yc - y0
    s00 = sdf[y0, x0]
    s01 = sdf[y0, x0 + 1]
    s10 = sdf[y0 + 1, x0]
    s11 = sdf[y0 + 1, x0 + 1]
    val = s00 * (1 - fx) * (1 - fy) + s01 * fx * (1 - fy) + s10 * (1 - fx) * fy + s11 * fx * fy
    gx = ((s01 - s00) * (1 - fy) + (s11 - s10) * fy) / sc
    gy = ((s10 - s00) * (1 - fx) + (s11 - s01) * fx) / sc
    dx = x - xc
    dy = y - yc
    dd = np.sqrt(dx * dx + dy * dy)
    if dd > 0.0:
        val -= sc * dd
        if dx != 0.0:
            gx = -dx / dd
        if dy != 0.0:
            gy = -dy / dd
    return val, gx, gy


__all__ = ["Silhouette", "off_occluder", "prepare_silhouette", "sample_sdf"]
