"""Two hands in one skin blob (touching or overlapping in an image): the blob's pixels
shared out between them (`split_blob`).

Each hand comes with its predicted ellipse in the image (its last own blob's shape at
its predicted centre) and its predicted depth. A pixel inside one predicted ellipse is
that hand's; inside both (where the hands overlap) it is the nearer hand's, the one in
front; inside neither, it goes to the hand whose ellipse is nearer in its own
(Mahalanobis) measure. Each share becomes a `Blob` with the moments of its pixels.

Works on the blob labels at the detection scale (``scale`` full-resolution pixels per
label pixel); centres, axes and boxes are full-resolution pixels [px], depths metres.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.vision.blobs import Blob, ellipse_from_moments


class HandEllipse(NamedTuple):
    """A hand's predicted ellipse in one image.

    Attributes:
        centre: (2,) (u, v) [px] full resolution.
        a: semi-major axis [px] (as `Blob.a`).
        b: semi-minor axis [px].
        angle: major axis direction [rad] from +u toward +v.
        depth: [m] the hand's predicted distance along the optical axis.
    """

    centre: np.ndarray
    a: float
    b: float
    angle: float
    depth: float

    @classmethod
    def of_blob(cls, blob: Blob, centre: ArrayLike, depth: float) -> HandEllipse:
        """The ellipse of ``blob``'s shape at ``centre`` (u, v) [px], ``depth`` [m]."""
        return cls(np.asarray(centre, np.float64).reshape(2), blob.a, blob.b, blob.angle, depth)

    def distance(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Mahalanobis-like distance of pixels (u, v) [px] (1 on the ellipse)."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        du, dv = u - self.centre[0], v - self.centre[1]
        x = c * du + s * dv
        y = -s * du + c * dv
        return np.sqrt((x / max(self.a, 1.0)) ** 2 + (y / max(self.b, 1.0)) ** 2)


class Split(NamedTuple):
    """A blob shared out between two hands.

    Attributes:
        blobs: (hand 0's share, hand 1's share), either None when it got no pixel.
        owner: (h, w) int8 at the label scale over the whole label image: 0 / 1 the
            hand owning the pixel, -1 off the blob.
        overlap: pixels [px^2, full resolution] inside both predicted ellipses (given to
            the nearer hand).
    """

    blobs: tuple[Blob | None, Blob | None]
    owner: np.ndarray
    overlap: float


def split_blob(
    labels: np.ndarray, blob: Blob, scale: float, hands: tuple[HandEllipse, HandEllipse]
) -> Split:
    """Share ``blob`` (its pixels: ``labels == blob.label``) out between two hands.

    Args:
        labels: (h, w) the label image the blob came from (detection scale).
        blob: the blob holding both hands.
        scale: full-resolution pixels per label pixel.
        hands: the two hands' predicted ellipses (full resolution).
    """
    d = float(scale)
    off = 0.5 * (d - 1.0)
    h, w = labels.shape
    x0 = int(blob.bbox[0] // d)
    y0 = int(blob.bbox[1] // d)
    x1 = min(int(np.ceil((blob.bbox[0] + blob.bbox[2]) / d)) + 1, w)
    y1 = min(int(np.ceil((blob.bbox[1] + blob.bbox[3]) / d)) + 1, h)
    sub = labels[y0:y1, x0:x1] == blob.label  # (hh, ww)
    vv, uu = np.nonzero(sub)
    u = (uu + x0) * d + off  # full-resolution pixel centres
    v = (vv + y0) * d + off
    d0 = hands[0].distance(u, v)
    d1 = hands[1].distance(u, v)
    both = (d0 <= 1.0) & (d1 <= 1.0)
    front = 0 if hands[0].depth <= hands[1].depth else 1
    own = np.where(d0 <= d1, 0, 1)  # outside both, or inside one: the nearer ellipse
    own = np.where((d0 <= 1.0) & (d1 > 1.0), 0, own)
    own = np.where((d1 <= 1.0) & (d0 > 1.0), 1, own)
    own = np.where(both, front, own)
    owner = np.full((h, w), -1, np.int8)
    owner[vv + y0, uu + x0] = own
    shares: list[Blob | None] = []
    for k in (0, 1):
        sel = own == k
        shares.append(_blob_of(u[sel], v[sel], d, blob.label) if sel.sum() >= 3 else None)
    return Split((shares[0], shares[1]), owner, float(both.sum()) * d * d)


def _blob_of(u: np.ndarray, v: np.ndarray, scale: float, label: int) -> Blob:
    """A blob from the full-resolution centres (u, v) [px] of its label pixels."""
    n = float(len(u))
    area = n * scale * scale
    cu, cv = float(u.mean()), float(v.mean())
    du, dv = u - cu, v - cv
    # moments of scale x scale pixel squares: each adds its own (scale^2 - 1)/12 spread
    own = (scale * scale - 1.0) / 12.0
    mu20 = float((du * du).sum()) + n * own
    mu02 = float((dv * dv).sum()) + n * own
    mu11 = float((du * dv).sum())
    (eu, ev), a, b, ang = ellipse_from_moments(n, cu * n, cv * n, mu20, mu02, mu11)
    half = 0.5 * scale
    bu0, bv0 = int(np.floor(u.min() - half + 0.5)), int(np.floor(v.min() - half + 0.5))
    bu1, bv1 = int(np.ceil(u.max() + half)), int(np.ceil(v.max() + half))
    return Blob(area, (eu, ev), a, b, ang, (bu0, bv0, bu1 - bu0, bv1 - bv0), label)


def full_mask(small: np.ndarray, scale: int, size: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: ``small`` (h, w) bool at the detection scale (``scale``
    full-resolution pixels per pixel) at full resolution ``size`` (W, H)."""
    w, h = size
    big = np.zeros((h, w), bool)
    rep = np.repeat(np.repeat(small, scale, axis=0), scale, axis=1)[:h, :w]
    big[: rep.shape[0], : rep.shape[1]] = rep
    return big


__all__ = ["HandEllipse", "Split", "full_mask", "split_blob"]
