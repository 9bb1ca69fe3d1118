"""Hand hypotheses: connected skin blobs as ellipses from second-order moments (thesis 4.2).

A blob's ellipse has the blob's centroid, orientation and the semi-axes of the uniform
ellipse with the same second moments (a = 2 sqrt(lambda_1), b = 2 sqrt(lambda_2) of the
covariance of the pixel coordinates). Pixel coordinates use OpenCV's integer-pixel-centre
convention [px].
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handbridge.jit import njit
from handbridge.vision.matching import epipolar_lines


@dataclass(frozen=True)
class Blob:
    """One connected skin region.

    Attributes:
        area: pixel count [px^2] (in full-resolution pixels).
        centroid: (u, v) [px].
        a: semi-major axis [px].
        b: semi-minor axis [px].
        angle: direction of the major axis [rad], from +u toward +v, in (-pi/2, pi/2].
        bbox: (u0, v0, width, height) [px] bounding box, full resolution.
        label: label of the blob in the labelled image it came from.
    """

    area: float
    centroid: tuple[float, float]
    a: float
    b: float
    angle: float
    bbox: tuple[int, int, int, int]
    label: int

    @property
    def ellipse(self) -> np.ndarray:
        """(5,) u, v, a, b, angle as stored in `ViewData.ellipse`."""
        return np.array([self.centroid[0], self.centroid[1], self.a, self.b, self.angle])

    def touches_border(self, width: int, height: int, margin: int = 2) -> bool:
        """Whether the bounding box reaches within ``margin`` px of the image border."""
        u0, v0, w, h = self.bbox
        return u0 <= margin or v0 <= margin or u0 + w >= width - margin or v0 + h >= height - margin


@dataclass(frozen=True)
class PairMeasures:
    """How well every left blob fits every right one: what stereo association weighs."""

    left_centroids: np.ndarray
    """(L, 2) [px]."""
    right_centroids: np.ndarray
    """(R, 2) [px]."""
    epipolar: np.ndarray
    """(L, R) [px] symmetric centroid-to-epipolar-line distance (mean of both views)."""
    area_ratio: np.ndarray
    """(L, R) larger over smaller area (>= 1)."""


def pair_measures(left: list[Blob], right: list[Blob], fundamental: ArrayLike) -> PairMeasures:
    """`PairMeasures` of two non-empty blob lists seen by a rig of ``fundamental`` matrix."""
    f = np.asarray(fundamental, dtype=np.float64)
    cl = np.array([b.centroid for b in left])  # (L, 2)
    cr = np.array([b.centroid for b in right])  # (R, 2)
    lr = epipolar_lines(f, cl)  # lines in the right image
    ll = epipolar_lines(f.T, cr)  # lines in the left image
    d = 0.5 * (np.abs(lr[:, :2] @ cr.T + lr[:, 2:3]) + np.abs(ll[:, :2] @ cl.T + ll[:, 2:3]).T)
    al = np.array([b.area for b in left])[:, None]
    ar = np.array([b.area for b in right])[None, :]
    return PairMeasures(cl, cr, d, np.maximum(al / ar, ar / al))


def ellipse_from_moments(
    m00: float, m10: float, m01: float, mu20: float, mu02: float, mu11: float
) -> tuple[tuple[float, float], float, float, float]:
    """Centroid, semi-axes a >= b and angle [rad] from raw/central image moments."""
    cu, cv = m10 / m00, m01 / m00
    c20, c02, c11 = mu20 / m00, mu02 / m00, mu11 / m00
    half_tr = 0.5 * (c20 + c02)
    disc = np.sqrt(max(0.25 * (c20 - c02) ** 2 + c11**2, 0.0))
    l1, l2 = half_tr + disc, max(half_tr - disc, 0.0)
    angle = 0.5 * np.arctan2(2.0 * c11, c20 - c02)
    return (float(cu), float(cv)), float(2.0 * np.sqrt(l1)), float(2.0 * np.sqrt(l2)), float(angle)


def seeded_components(
    prob: np.ndarray, low: int, high: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hysteresis as connected components: (labels, stats, seeded (n,) bool).

    Components of ``prob >= low`` (8-connected) that hold a pixel ``>= high``.
    """
    _, lowm = cv2.threshold(prob, low - 1, 1, cv2.THRESH_BINARY)
    h, w = lowm.shape[:2]
    # 16-bit labels are much faster; an h x w image has at most ceil(h/2) ceil(w/2)
    # 8-connected components, so they cannot overflow below that size
    small = ((h + 1) // 2) * ((w + 1) // 2) < 65535
    ltype = cv2.CV_16U if small else cv2.CV_32S
    # the labels alone, then their statistics and seeds in one compiled pass: OpenCV's
    # statistics pass cost about twice its labelling (bench_perception's waving-large
    # hand region, 67k px: 0.35 of 0.45 ms per view; now 0.07 of 0.17); the same labels
    # and statistics
    n, labels = cv2.connectedComponents(lowm, connectivity=8, ltype=ltype)
    stats, seeded = _label_stats(prob, labels, n, high)
    return labels, stats, seeded


@njit
def _label_stats(
    prob: np.ndarray, labels: np.ndarray, n: int, high: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per label of ``labels`` (h, w) (``n`` labels, 0 the background): (n, 5) int32
    statistics as ``cv2.connectedComponentsWithStats`` gives them (left, top, width,
    height, area [px]; zeros for a label without pixels, which only the background can
    be) and (n,) bool, whether a pixel of ``prob`` (h, w) under it is ``>= high``
    (label 0 never)."""
    h, w = labels.shape
    lo_x = np.full(n, w, np.int64)
    lo_y = np.full(n, h, np.int64)
    hi_x = np.full(n, -1, np.int64)
    hi_y = np.full(n, -1, np.int64)
    area = np.zeros(n, np.int64)
    seeded = np.zeros(n, np.bool_)
    for i in range(h):
        j = 0
        while j < w:  # the row's runs of one label
            lab = labels[i, j]
            start = j
            seed = False
            while j < w and labels[i, j] == lab:
                seed |= prob[i, j] >= high
                j += 1
            area[lab] += j - start
            lo_x[lab] = min(lo_x[lab], start)
            hi_x[lab] = max(hi_x[lab], j - 1)
            lo_y[lab] = min(lo_y[lab], i)
            hi_y[lab] = i
            seeded[lab] |= seed
    stats = np.empty((n, 5), np.int32)
    for k in range(n):
        if area[k] == 0:
            stats[k] = 0
            continue
        stats[k, 0] = lo_x[k]
        stats[k, 1] = lo_y[k]
        stats[k, 2] = hi_x[k] - lo_x[k] + 1
        stats[k, 3] = hi_y[k] - lo_y[k] + 1
        stats[k, 4] = area[k]
    if n > 0:
        seeded[0] = False
    return stats, seeded


@njit
def _box_moments(labels: np.ndarray, boxes: np.ndarray, which: np.ndarray) -> np.ndarray:
    """(K, 6) m00, m10, m01, mu20, mu02, mu11 of label ``which[k]`` inside its bounding
    box ``boxes[k]`` (x, y, w, h) [px], coordinates relative to the box corner (as
    ``cv2.moments`` of the box's binary sub-image)."""
    out = np.zeros((len(which), 6))
    for q in range(len(which)):
        x0, y0, bw, bh = boxes[q, 0], boxes[q, 1], boxes[q, 2], boxes[q, 3]
        lab = which[q]
        m00 = 0.0
        m10 = 0.0
        m01 = 0.0
        m20 = 0.0
        m02 = 0.0
        m11 = 0.0
        for i in range(bh):
            row = 0.0
            rx = 0.0
            rxx = 0.0
            for j in range(bw):
                if labels[y0 + i, x0 + j] == lab:
                    row += 1.0
                    rx += j
                    rxx += j * j
            m00 += row
            m10 += rx
            m01 += i * row
            m20 += rxx
            m02 += i * i * row
            m11 += i * rx
        if m00 > 0:
            cx = m10 / m00
            cy = m01 / m00
            out[q, 0] = m00
            out[q, 1] = m10
            out[q, 2] = m01
            out[q, 3] = m20 - cx * m10
            out[q, 4] = m02 - cy * m01
            out[q, 5] = m11 - cx * m01
    return out


def blobs_from_components(
    labels: np.ndarray,
    stats: np.ndarray,
    keep: np.ndarray,
    min_area: float,
    scale: float = 1.0,
    max_blobs: int = 8,
) -> list[Blob]:
    """Ellipses of the labelled components flagged in ``keep`` (see `find_blobs`)."""
    n = len(stats)
    if n <= 1:
        return []
    areas = stats[:, cv2.CC_STAT_AREA].astype(np.float64) * scale * scale
    ok = keep & (areas >= min_area)
    ok[0] = False
    order = np.flatnonzero(ok)[np.argsort(-areas[ok])][:max_blobs]
    out: list[Blob] = []
    off = 0.5 * (scale - 1.0)  # pixel k of a downsampled image is at scale*k + off
    mom = _box_moments(labels, np.ascontiguousarray(stats[order, :4], dtype=np.int64), order)
    for q, lab in enumerate(order.tolist()):
        x, y, w, h = (int(v) for v in stats[lab, :4])
        (cu, cv), a, b, ang = ellipse_from_moments(*(float(v) for v in mom[q]))
        out.append(
            Blob(
                area=float(areas[lab]),
                centroid=((cu + x) * scale + off, (cv + y) * scale + off),
                a=a * scale,
                b=b * scale,
                angle=ang,
                bbox=(
                    int(x * scale),
                    int(y * scale),
                    int(np.ceil(w * scale)),
                    int(np.ceil(h * scale)),
                ),
                label=lab,
            )
        )
    return out


def find_blobs(
    mask: np.ndarray, min_area: float, scale: float = 1.0, max_blobs: int = 8
) -> list[Blob]:
    """Connected components of a mask as ellipses, largest first.

    Args:
        mask: (h, w) bool or uint8 skin mask, possibly downsampled.
        min_area: smallest blob kept [px^2, full-resolution pixels].
        scale: full-resolution pixels per mask pixel (2 for a half-size mask); centroids,
            axes and boxes are returned in full-resolution pixels.
        max_blobs: at most this many blobs (the largest).
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    return blobs_from_components(
        labels, stats, np.ones(len(stats), bool), min_area, scale, max_blobs
    )
