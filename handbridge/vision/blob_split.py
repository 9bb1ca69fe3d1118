"""Two hands in one skin blob (touching or overlapping in an image): the blob's pixels
shared out between them, by their predictions (`split_blob`) or, for a blob of two
hands side by side, at the gap or neck between them (`gap_split`).

Each hand comes with its predicted ellipse in the image (its last own blob's shape at
its predicted centre) and its predicted depth. A pixel inside one predicted ellipse is
that hand's; inside both (where the hands overlap) it is the nearer hand's, the one in
front; inside neither, it goes to the hand whose ellipse is nearer in its own
(Mahalanobis) measure. Each share becomes a `Blob` with the moments of its pixels.

`gap_split` needs no prediction: a blob grouped from parts across an object (two hands
holding one bar: each hand's parts, and the bar between the hands) or two hands touching
at their ends is cut across its major axis where the fewest of its pixels lie, when that
is a gap or a neck, with at least ``min_share`` of the pixels on each side.

Works on the blob labels at the detection scale (``scale`` full-resolution pixels per
label pixel); centres, axes and boxes are full-resolution pixels [px], depths metres.
"""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Set as AbstractSet
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.vision.blobs import Blob, ellipse_from_moments
from handbridge.vision.hand_assignment import (
    AssignmentConfig,
    one_hand_extent,
    stereo_candidates,
)

if TYPE_CHECKING:
    from handbridge.stereo import StereoRig
    from handbridge.vision.views import ViewProcessor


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
    labels: np.ndarray,
    blob: Blob,
    scale: float,
    hands: tuple[HandEllipse, HandEllipse],
    others: AbstractSet[int] = frozenset(),
    pixels: tuple[np.ndarray, np.ndarray] | None = None,
) -> Split:
    """Share ``blob`` (its pixels: `blob_pixels`) out between two hands.

    Args:
        labels: (h, w) the label image the blob came from (detection scale).
        blob: the blob holding both hands.
        scale: full-resolution pixels per label pixel.
        hands: the two hands' predicted ellipses (full resolution).
        others: the labels of the view's other blobs (never this blob's parts).
        pixels: the blob's `blob_pixels` where already found (the same ``others``).
    """
    vv, uu = blob_pixels(labels, blob, scale, others) if pixels is None else pixels
    return _shares(labels.shape, vv, uu, float(scale), blob.label, hands)


def _shares(
    shape: tuple[int, ...],
    vv: np.ndarray,
    uu: np.ndarray,
    d: float,
    label: int,
    hands: tuple[HandEllipse, HandEllipse],
) -> Split:
    """`split_blob` of the label pixels (vv, uu) (rows, columns, label scale)."""
    h, w = shape[:2]
    off = 0.5 * (d - 1.0)
    u = uu * d + off  # full-resolution pixel centres
    v = vv * d + off
    d0 = hands[0].distance(u, v)
    d1 = hands[1].distance(u, v)
    both = (d0 <= 1.0) & (d1 <= 1.0)
    front = 0 if hands[0].depth <= hands[1].depth else 1
    own = np.where(d0 <= d1, 0, 1)  # outside both, or inside one: the nearer ellipse
    own = np.where((d0 <= 1.0) & (d1 > 1.0), 0, own)
    own = np.where((d1 <= 1.0) & (d0 > 1.0), 1, own)
    own = np.where(both, front, own)
    owner = np.full((h, w), -1, np.int8)
    owner[vv, uu] = own
    shares: list[Blob | None] = []
    for k in (0, 1):
        sel = own == k
        shares.append(_blob_of(u[sel], v[sel], d, label) if sel.sum() >= 3 else None)
    return Split((shares[0], shares[1]), owner, float(both.sum()) * d * d)


def blob_pixels(
    labels: np.ndarray, blob: Blob, scale: float, others: AbstractSet[int] = frozenset()
) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) at the label scale of ``blob``'s pixels: its label's and, for a
    blob grouped from parts (its area more than its label's pixels), the largest other
    labels in its box until their areas make up its own (``others``: labels of other
    blobs, never its parts)."""
    d = float(scale)
    h, w = labels.shape
    x0 = max(int(blob.bbox[0] // d), 0)
    y0 = max(int(blob.bbox[1] // d), 0)
    x1 = min(int(np.ceil((blob.bbox[0] + blob.bbox[2]) / d)) + 1, w)
    y1 = min(int(np.ceil((blob.bbox[1] + blob.bbox[3]) / d)) + 1, h)
    sub = labels[y0:y1, x0:x1]
    # the box's labels (ascending) and their pixel counts, as np.unique gives them
    every = np.bincount(sub.ravel())
    ids = np.flatnonzero(every)
    counts = every[ids]
    keep = {int(blob.label)}
    total = float(counts[ids == blob.label].sum()) * d * d
    for i in np.argsort(-counts):
        if total >= 0.98 * blob.area:
            break
        lab = int(ids[i])
        if lab == 0 or lab in keep or lab in others:
            continue
        keep.add(lab)
        total += float(counts[i]) * d * d
    if len(keep) > 1:
        member = np.zeros(max(len(every), max(keep) + 1), bool)
        member[list(keep)] = True
        mask = member[sub]
    else:
        mask = sub == blob.label
    vv, uu = np.nonzero(mask)
    return vv + y0, uu + x0


def gap_split(
    labels: np.ndarray,
    blob: Blob,
    scale: float,
    others: AbstractSet[int] = frozenset(),
    valley: float = 0.3,
    min_share: float = 0.25,
    pixels: tuple[np.ndarray, np.ndarray] | None = None,
) -> Split | None:
    """``blob`` (its pixels: `blob_pixels`) cut in two across its major axis at its
    fewest pixels, or None where that is no gap or neck.

    The pixels' counts along the major axis (one label pixel a bin) are least at the
    cut among the places leaving at least ``min_share`` of the pixels on each side; it
    is a gap or a neck when that count is at most ``valley`` times the smaller of the
    two sides' largest counts (over three bins). ``Split.overlap`` is 0; the shares are in
    the order along the major axis (+u first for a level blob). ``pixels``: the blob's
    `blob_pixels` where already found (the same ``others``).
    """
    d = float(scale)
    vv, uu = blob_pixels(labels, blob, d, others) if pixels is None else pixels
    n = len(vv)
    if n < 8:
        return None
    c, s = np.cos(blob.angle), np.sin(blob.angle)
    along = c * uu + s * vv  # [label px]
    bins = np.floor(along - along.min()).astype(np.intp)
    count = np.bincount(bins).astype(np.float64)
    prof = np.convolve(count, np.ones(3) / 3.0, mode="same")  # the sides' widths
    cum = np.cumsum(count) / n
    ok = np.flatnonzero((cum >= min_share) & (cum <= 1.0 - min_share))
    if len(ok) == 0:
        return None
    cut = int(ok[np.argmin(count[ok])])
    peak = min(float(prof[: cut + 1].max()), float(prof[cut + 1 :].max(initial=0.0)))
    if peak <= 0.0 or count[cut] > valley * peak:
        return None
    own = (bins > cut).astype(np.int8)
    owner = np.full(labels.shape, -1, np.int8)
    owner[vv, uu] = own
    off = 0.5 * (d - 1.0)
    u, v = uu * d + off, vv * d + off
    shares = [_blob_of(u[own == k], v[own == k], d, blob.label) for k in (0, 1)]
    return Split((shares[0], shares[1]), owner, 0.0)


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


class ViewHands:
    """One view's blobs this frame and which belongs to which hand."""

    def __init__(self, blobs: list[Blob], labels: np.ndarray | None) -> None:
        self.blobs = blobs
        self.labels = labels
        # blob index -> the split owner map (int8, label scale) and the hand it went to
        self.split: dict[int, tuple[np.ndarray, int]] = {}
        # blob index -> the hand in front, for a blob holding both hands' predicted
        # centres but not split (one hides the other: the blob is the front hand's)
        self.front: dict[int, int] = {}
        # blob indices of shares cut at a gap or neck (`gap_split`): each holds one
        # hand's own pixels, as a blob of its own does
        self.cut: set[int] = set()

    def own(self, j: int) -> bool:
        """Whether blob ``j`` holds one hand's own pixels: not split, or cut at a gap."""
        return j not in self.split or j in self.cut

    def others(self, j: int) -> set[int]:
        """The labels of the blobs other than blob ``j``."""
        return {b.label for i, b in enumerate(self.blobs) if i != j}

    def replace(self, j: int, a: Blob, b: Blob, owner: np.ndarray, cut: bool) -> None:
        """Blob ``j`` replaced by its two shares ``a`` (owner 0) and ``b`` (owner 1)."""
        self.blobs = [*self.blobs[:j], a, b, *self.blobs[j + 1 :]]

        def shift(i: int) -> int:
            return i + 1 if i > j else i

        self.split = {shift(i): v for i, v in self.split.items()}
        self.split[j], self.split[j + 1] = (owner, 0), (owner, 1)
        self.front = {shift(i): v for i, v in self.front.items()}
        self.cut = {shift(i) for i in self.cut} | ({j, j + 1} if cut else set())


def keep_parts(processor: ViewProcessor, shares: Iterable[Blob]) -> None:
    """Each share cut at a gap (`gap_split`) measured as a blob grouped with its parts
    is: the skin parts in its region are the hand's (its fingers below the bar it holds,
    cut off its palm), not only those an object borders. A share's box is no blob's box
    of this frame, so the region found no group for it and dropped the fingers below the
    bar (tuning handover 11: the left hand's fit rejected from frame 47 as the right hand
    took the bar)."""
    for b in shares:
        processor.keep_parts(b.bbox)


def split_one_view(
    views: list[ViewHands],
    rig: StereoRig,
    config: AssignmentConfig,
    scale: float,
    length: float,
    parts: tuple[ViewProcessor, ViewProcessor],
) -> bool:
    """A blob of two hands' extent in one view only, its two hands two blobs of their
    own in the other, cut at its gap or neck (`gap_split`) when each share pairs with
    one of those blobs as one hand: two hands holding one object, or one hand's fingers
    before the other hand's, that touch in one camera's image and not in the other's
    (`split_wide` cuts only a pair wide in both views; one wide blob pairs with neither
    hand's blob of the other view as one hand, and no track starts).

    The blob's area is within ``start_ratio`` of the two blobs' sum; each share pairs
    (`stereo_candidates`) with a blob of its own, in the same order along the image
    rows, within ``start_ratio`` in area and of one hand's extent (``start_extent``,
    `one_hand_extent`) at the depth the pair triangulates to, and the blob is of two
    hands' extent at the shares' mean depth (``length``: [m] the longer hand's;
    ``scale``: full-resolution pixels per label pixel; ``parts``: the views' blob
    searches). At most one blob a view; True when one was cut."""
    focal = float(rig.left.fx)
    cut = False
    for k in (0, 1):
        mine, theirs = views[k], views[1 - k]
        if mine.labels is None:
            continue
        free = [i for i, b in enumerate(theirs.blobs) if i not in theirs.split]
        free = [i for i in free if i not in theirs.front]
        if len(free) < 2:
            continue
        for j, blob in enumerate(mine.blobs):
            if j in mine.split or j in mine.front or not _holds_two(blob, theirs, free, config):
                continue
            gap = gap_split(mine.labels, blob, scale, mine.others(j))
            if gap is None or gap.blobs[0] is None or gap.blobs[1] is None:
                continue
            shares = [gap.blobs[0], gap.blobs[1]]
            pairs = _share_pairs(shares, theirs.blobs, free, k, rig, config, focal, length)
            if pairs is None:
                continue
            depth = 0.5 * (pairs[0] + pairs[1])
            if float(blob.a) * depth <= config.start_extent * focal * length:
                continue
            mine.replace(j, shares[0], shares[1], gap.owner, True)
            keep_parts(parts[k], shares)
            cut = True
            break
    return cut


def _holds_two(blob: Blob, theirs: ViewHands, free: list[int], config: AssignmentConfig) -> bool:
    """Whether ``blob``'s area lies within ``start_ratio`` of the summed areas of two of
    the other view's blobs ``free`` (indices into ``theirs.blobs``)."""
    areas = [float(theirs.blobs[i].area) for i in free]
    r = config.start_ratio
    a = float(blob.area)
    return any(
        areas[x] + areas[y] <= r * a and a <= r * (areas[x] + areas[y])
        for x in range(len(areas))
        for y in range(x + 1, len(areas))
    )


def _share_pairs(
    shares: list[Blob],
    others: list[Blob],
    free: list[int],
    k: int,
    rig: StereoRig,
    config: AssignmentConfig,
    focal: float,
    length: float,
) -> tuple[float, float] | None:
    """The depths [m] of the two shares (of view ``k``) each paired, as one hand, with
    a blob of its own among the other view's ``free`` blobs, the pairs in the same
    order along the rows; None when they are not."""
    theirs = [others[i] for i in free]
    cands = (
        stereo_candidates(shares, theirs, rig, config)
        if k == 0
        else stereo_candidates(theirs, shares, rig, config)
    )
    best: list[tuple[float, int, float] | None] = [None, None]
    for c in cands:
        s, o = (c.left, c.right) if k == 0 else (c.right, c.left)
        depth = float(c.centre[2])
        if c.ratio > config.start_ratio:
            continue
        if one_hand_extent(shares[s], theirs[o], depth, focal, length) > config.start_extent:
            continue
        b = best[s]
        if b is None or c.cost < b[0]:
            best[s] = (c.cost, o, depth)
    b0, b1 = best
    if b0 is None or b1 is None or b0[1] == b1[1]:
        return None
    du_mine = shares[1].centroid[0] - shares[0].centroid[0]
    du_theirs = theirs[b1[1]].centroid[0] - theirs[b0[1]].centroid[0]
    if du_mine * du_theirs <= 0.0:
        return None
    return (b0[2], b1[2])


def full_mask(small: np.ndarray, scale: int, size: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: ``small`` (h, w) bool at the detection scale (``scale``
    full-resolution pixels per pixel) at full resolution ``size`` (W, H)."""
    w, h = size
    if small.size == 0:
        return np.zeros((h, w), bool)
    rep = _repeated(np.ascontiguousarray(small, dtype=bool), int(scale))
    if rep.shape == (h, w):  # the detection scale divides the image: nothing to crop
        return rep
    big = np.zeros((h, w), bool)
    rep = rep[:h, :w]
    big[: rep.shape[0], : rep.shape[1]] = rep
    return big


# a byte repeated 1, 2 or 4 times in one unsigned word: (word type, multiplier)
_WORDS = {1: (np.uint8, 0x01), 2: (np.uint16, 0x0101), 4: (np.uint32, 0x01010101)}


def _repeated(small: np.ndarray, scale: int) -> np.ndarray:
    """(h * scale, w * scale) bool: each pixel of ``small`` (h, w) bool repeated scale x
    scale times (nearest-neighbour upscaling by a whole factor). For a scale of 1, 2 or
    4 each byte becomes one word of ``scale`` equal bytes (the row's pixels repeated
    along it at once), the rows then repeated: several times faster than an image
    resize of the mask, the same pixels."""
    if scale not in _WORDS:
        return np.repeat(np.repeat(small, scale, axis=0), scale, axis=1)
    word, ones = _WORDS[scale]
    row = small.view(np.uint8).astype(word) * word(ones)
    out = np.repeat(row, scale, axis=0).view(np.uint8)
    return out.reshape(small.shape[0] * scale, small.shape[1] * scale).view(bool)


__all__ = [
    "HandEllipse",
    "Split",
    "ViewHands",
    "blob_pixels",
    "full_mask",
    "gap_split",
    "keep_parts",
    "split_blob",
    "split_one_view",
]
