"""Per-view processing: one camera image to the hand's region, contour and fingertip
candidates (`ViewProcessor`, one per camera; its result a frozen `View`).

In each image: skin probability and hysteresis at ``detect_scale`` to find hand blobs,
skin parts of the hand cut off by an object grouped with it (``group_parts``); then, at
full resolution in the hand blob's region, the hand's mask (the largest seeded skin
component) and its parts (grouped ones; in a region without any, skin bordered by an
object: a fingertip sliver beyond it; smaller slivers down to ``sliver_area`` wherever an
object borders them), its sub-pixel contour resampled to
``contour_points`` and the fingertip candidates (k-curvature, circle fits). The same
processor gives the view's palm rim, the pixels that may hide the hand (the model fit's
occluder) and adapts its skin model from a confidently tracked hand. Units: pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from handbridge.jit import njit
from handbridge.vision.blobs import (
    Blob,
    blobs_from_components,
    ellipse_from_moments,
    seeded_components,
)
from handbridge.vision.contours import extract_contour
from handbridge.vision.fingertips import TipCandidates, detect_fingertips
from handbridge.vision.hand_region import HandRegion, spills
from handbridge.vision.matching import resample_count
from handbridge.vision.observation import ViewData
from handbridge.vision.part_groups import group_by_hand
from handbridge.vision.skin import AdaptiveSkin
from handbridge.vision.tracker_config import TrackerConfig

_GAP_STEPS = np.linspace(0.0, 1.0, 24)[1:-1, None]
"""Fractions of the way between two blob centroids sampled to judge the pixels between."""


@dataclass(frozen=True)
class View:
    """One image's per-frame results.

    Attributes:
        blob: the hand blob of this view, or None.
        mask: (h, w) bool the hand's mask in the region, or None (no hand found there).
        origin: (u, v) [px] of the region's top-left pixel.
        contour: (N, 2) [px] the hand's contour (empty: too short or no hand).
        tips: the fingertip candidates on ``contour``.
        leaving: the blob touches the image border.
        roi: (h, w, 3) the image region the mask covers, or None.
        parts: contours (full-image px) of skin parts cut off the hand by an object (see
            ``TrackerConfig.group_parts``); the tracked contour, palm rim and tips use
            the hand alone.
        whole: (h, w) bool the region mask of the hand with its parts (None: no parts,
            ``mask``).
        gate: the hand region that cut the skin (`handbridge.vision.hand_region`), or
            None (ungated, or the hand lay within its region).
        slivers: (h, w) bool the pixels of ``whole`` joined as slivers smaller than a
            part (``TrackerConfig.sliver_area``), or None.
    """

    blob: Blob | None = None
    mask: np.ndarray | None = None
    origin: tuple[int, int] = (0, 0)
    contour: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tips: TipCandidates = field(default_factory=TipCandidates.empty)
    leaving: bool = False
    roi: np.ndarray | None = None
    parts: list[np.ndarray] = field(default_factory=list)
    whole: np.ndarray | None = None
    gate: HandRegion | None = None
    slivers: np.ndarray | None = None

    @property
    def silhouette(self) -> np.ndarray | None:
        """The ROI mask of the hand with its parts (the fit's silhouette)."""
        return self.whole if self.whole is not None else self.mask

    def outline(self, whole: bool = True) -> np.ndarray:
        """(N, 2) [px] the hand's silhouette contour for the fit: the tracked contour
        followed (with ``whole``) by those of the parts cut off by an object (each
        closed)."""
        if not self.parts or not whole:
            return self.contour
        return np.concatenate([self.contour, *self.parts])

    def data(self, ids: np.ndarray, seen: np.ndarray) -> ViewData:
        """The view's 2D data for the observation; ``ids`` (5,) is each finger's
        candidate index in this view (-1: none), ``seen`` (5,) bool the frame's tips."""
        tips = np.full((5, 2), np.nan)
        ell = self.blob.ellipse if self.blob is not None else np.full(5, np.nan)
        n = len(self.tips.samples)
        for f, i in enumerate(np.asarray(ids, dtype=int).tolist()):
            if 0 <= i < n:
                tips[f] = self.tips.apex[i]
        return ViewData(self.contour, tips, np.isfinite(tips).all(axis=1) & seen, ell)


class ViewProcessor:
    """One camera's per-frame processing (see the module docstring).

    Args:
        config: the tracker's settings.
        skin: this camera's adaptive skin model.
        focal: [px] the camera's focal length (x).
        tip_radius: [m] the hand's largest fingertip radius.
    """

    def __init__(
        self, config: TrackerConfig, skin: AdaptiveSkin, focal: float, tip_radius: float
    ) -> None:
        self.config = config
        self.skin = skin
        self._focal = focal
        self._tip_radius = tip_radius
        self._lo = int(np.ceil(config.skin.t_min * 255.0))
        self._hi = int(np.ceil(config.skin.t_max * 255.0))
        self._kernels: dict[int, np.ndarray] = {}
        # boxes of this frame's blobs grouped with their parts: blob box -> group box
        self._grouped: dict[tuple[int, int, int, int], tuple[int, int, int, int]] = {}
        self._palette: np.ndarray | None = None  # background colours
        self._cut = False  # this frame's blobs were cut to the hand's region
        self._palette_frame = -1
        self._frame = 0  # the last `blobs` call's frame number
        # the last `blobs` call's labels at detect_scale (a blob's ``label``), or None
        self.labels: np.ndarray | None = None
        # parts grouped per hand (two hands in view: `part_groups`), else greedily
        self.per_hand = False

    def set_tip_radius(self, tip_radius: float) -> None:
        """Use ``tip_radius`` [m] from now on (the tracker's hand model was rescaled)."""
        self._tip_radius = float(tip_radius)

    def reset(self) -> None:
        """Forget the skin adaptation and the background colours."""
        self.skin.reset()
        self._palette = None
        self._palette_frame = -1

    # ---------------------------------------------------------------------- blobs
    def blobs(self, image: np.ndarray, frame: int, gate: HandRegion | None = None) -> list[Blob]:
        """The hand blobs of ``image`` (largest first), parts merged as configured;
        ``frame`` numbers the tracker's frames (the background colours' refresh); with a
        ``gate``, skin outside that hand region does not count when the skin it holds
        spills out of it (`hand_region.spills`)."""
        cfg = self.config
        h, w = image.shape[:2]
        d = cfg.detect_scale
        small = cv2.resize(image, (w // d, h // d), interpolation=cv2.INTER_NEAREST)
        prob = self.skin.probability(small)
        labels, stats, seeded = seeded_components(prob, self._lo, self._hi)
        self._cut = False
        self._frame = frame
        if gate is not None:  # cut what spills out of the hand's region
            inside = gate.mask(prob.shape, (0, 0), float(d))
            areas = np.where(seeded, stats[:, cv2.CC_STAT_AREA], 0)
            if spills(labels, areas, inside, gate.spill):
                prob[~inside] = 0
                labels, stats, seeded = seeded_components(prob, self._lo, self._hi)
                self._cut = True
        self.labels = labels
        if cfg.group_parts <= 0.0:
            return blobs_from_components(labels, stats, seeded, cfg.min_hand_area, scale=float(d))
        parts = blobs_from_components(
            labels, stats, seeded, cfg.part_area * cfg.min_hand_area, scale=float(d)
        )
        self._grouped.clear()
        blobs = [b for b in parts if b.area >= cfg.min_hand_area]
        if len(parts) >= 2 and blobs:
            merged = self._group(image, small, prob, labels, parts, frame)
            if merged:
                # a hand cut into comparable pieces is one blob for tracking
                absorbed = {id(x) for g in merged.values() for x in g[1:]}
                blobs = [merged[id(b)][0] if id(b) in merged else b for b in blobs]
                blobs = [b for b in blobs if id(b) not in absorbed]
        return blobs

    def _group(
        self,
        image: np.ndarray,
        small: np.ndarray,
        prob: np.ndarray,
        labels: np.ndarray,
        parts: list[Blob],
        frame: int,
    ) -> dict[int, tuple[Blob, ...]]:
        """Find the skin parts of each hand blob cut off by an object (see
        ``TrackerConfig.group_parts``): ``self._grouped`` maps a blob's box to the box
        around it and its parts.

        A smaller blob is a part of a larger one (of at least ``min_hand_area``) when
        their boxes are within ``group_parts`` times the larger box's longer side and
        the pixels between their centroids that are on neither blob are mostly an
        object: neither skin nor a background colour. Each part joins the largest
        such blob, or with ``per_hand`` (two hands in view) the nearest one
        (`part_groups.group_by_hand`). Returns, by ``id`` of a hand blob with parts of
        at least ``merge_parts`` of its area, the merged blob followed by the parts it
        absorbed.
        """
        cfg = self.config
        d = float(cfg.detect_scale)
        bg = self.palette(image, frame)
        hh, ww = labels.shape

        def joins(i: int, j: int) -> bool:
            # part j within reach of blob i, the pixels between them mostly an object
            big, b = parts[i], parts[j]
            if _box_gap(big.bbox, b.bbox) > cfg.group_parts * max(big.bbox[2], big.bbox[3]):
                return False
            c0 = (np.asarray(big.centroid) - 0.5 * (d - 1.0)) / d
            c1 = (np.asarray(b.centroid) - 0.5 * (d - 1.0)) / d
            uv = np.rint(c0 + _GAP_STEPS * (c1 - c0)).astype(np.intp)
            uv[:, 0] = np.clip(uv[:, 0], 0, ww - 1)
            uv[:, 1] = np.clip(uv[:, 1], 0, hh - 1)
            lab = labels[uv[:, 1], uv[:, 0]]
            gap = (lab != big.label) & (lab != b.label)
            if gap.sum() < 2:
                return False
            px = small[uv[gap, 1], uv[gap, 0]].astype(np.int64) >> 4
            code = px[:, 0] << 8 | px[:, 1] << 4 | px[:, 2]
            obj = (prob[uv[gap, 1], uv[gap, 0]] < self._lo) & ~bg[code]
            return bool(obj.mean() >= 0.6)

        if self.per_hand:
            groups = group_by_hand(parts, cfg.min_hand_area, joins)
        else:
            groups = _greedy_groups(parts, cfg.min_hand_area, joins)
        out: dict[int, tuple[Blob, ...]] = {}
        for idx in groups:
            group = [parts[i] for i in idx]
            big = group[0]
            box = _union_box([b.bbox for b in group])
            self._grouped[big.bbox] = box
            if sum(b.area for b in group[1:]) >= cfg.merge_parts * big.area:
                m = _merge_blobs(group)
                self._grouped[m.bbox] = box
                out[id(big)] = (m, *group[1:])
        return out

    def keep_parts(self, bbox: tuple[int, int, int, int]) -> None:
        """Measure the blob of box ``bbox`` as one grouped with its parts (this frame):
        its region keeps the skin parts within it (`blob_split.keep_parts`)."""
        self._grouped[bbox] = bbox

    def palette(self, image: np.ndarray, frame: int) -> np.ndarray:
        """(4096,) bool: the background colours of this view (those of the image border,
        16 levels per channel, widened by one level; code r*256 + g*16 + b of the
        channels as stored), refreshed every ``adapt_every * 4`` frames."""
        bg = self._palette
        if bg is None or (
            frame % (4 * self.config.adapt_every) == 0 and self._palette_frame != frame
        ):
            border = np.concatenate(
                [image[:3, ::4].reshape(-1, 3), image[-3:, ::4].reshape(-1, 3),
                 image[::4, :3].reshape(-1, 3), image[::4, -3:].reshape(-1, 3)]
            )  # fmt: skip
            q = border >> 4
            occ = np.zeros((18, 18, 18), bool)
            occ[q[:, 0] + 1, q[:, 1] + 1, q[:, 2] + 1] = True
            grown = occ.copy()
            for ax in range(3):
                grown |= np.roll(occ, 1, axis=ax) | np.roll(occ, -1, axis=ax)
            bg = np.ascontiguousarray(grown[1:17, 1:17, 1:17]).reshape(-1)
            self._palette = bg
            self._palette_frame = frame
        return bg

    # --------------------------------------------------------------------- region
    def region(
        self,
        image: np.ndarray,
        blob: Blob,
        depth: float,
        exclude: np.ndarray | None = None,
        gate: HandRegion | None = None,
        tip_radius: float | None = None,
    ) -> View:
        """The hand in ``blob``'s region at full resolution: mask, parts, contour and
        fingertip candidates (``depth`` [m]: the hand's, for the tip radius in px);
        ``exclude`` (H, W) bool: pixels that are not this hand's (another hand's); with
        a ``gate``, skin outside that hand region does not count when the hand's skin
        spills out of it (`hand_region.spills`) or the skin of this frame's blobs did
        (the view's ``gate`` says whether it cut); ``tip_radius`` [m]: the hand's largest
        fingertip radius (None: the processor's; hands of two sizes share a processor)."""
        cfg = self.config
        h, w = image.shape[:2]
        group = self._grouped.get(blob.bbox)
        u0, v0, bw, bh = blob.bbox if group is None else group
        m = cfg.roi_margin
        x0, y0 = max(u0 - m, 0), max(v0 - m, 0)
        x1, y1 = min(u0 + bw + m, w), min(v0 + bh + m, h)
        roi = image[y0:y1, x0:x1]
        prob = self.skin.probability(roi)
        if exclude is not None:  # (the lookup's own array: zeroed in place)
            prob[exclude[y0:y1, x0:x1]] = 0
        # the hand: the largest seeded (hysteresis) component in the region
        lab, stats, seeded = seeded_components(prob, self._lo, self._hi)
        seeded[0] = False
        if gate is not None:  # cut what spills out of the hand's region
            inside = gate.mask(prob.shape, (x0, y0))
            areas = np.where(seeded, stats[:, cv2.CC_STAT_AREA], 0)
            if self._cut or spills(lab, areas, inside, gate.spill):
                prob[~inside] = 0
                lab, stats, seeded = seeded_components(prob, self._lo, self._hi)
                seeded[0] = False
            else:
                gate = None  # the hand lies within its region: left whole
        if not seeded.any():
            return View(blob=blob, gate=gate)
        areas = np.where(seeded, stats[:, cv2.CC_STAT_AREA], -1)
        main = int(np.argmax(areas))
        hand = lab == main
        contour = extract_contour(hand, offset=(x0, y0), step=1.0)
        parts: list[np.ndarray] = []
        whole = None
        others: list[int] = []
        slivers: list[int] = []
        if cfg.group_parts > 0.0:
            big = areas >= cfg.part_area * cfg.min_hand_area
            others = [j for j in np.flatnonzero(big).tolist() if j != main]
            # smaller than a part: a fingertip showing a few pixels beyond an object's
            # edge in one view (15-30 px^2) joins only where an object borders it
            if cfg.sliver_area > 0.0:
                small = ~big & (areas >= cfg.sliver_area * cfg.min_hand_area)
                slivers = [j for j in np.flatnonzero(small).tolist() if j != main]
        if (others and group is None) or slivers:
            bg = self.palette(image, self._frame)

            def bordered(js: list[int]) -> list[int]:
                return [j for j in js if _borders_object(lab, prob, roi, stats[j], j, self._lo, bg)]

            if group is None:
                # no part found at detect_scale: a sliver of a finger beside an object (a
                # fingertip showing below a held cylinder) is a part where an object
                # borders it
                others = bordered(others)
            slivers = bordered(slivers)
            others += slivers
        # the hand cut apart by an object: its other seeded parts join the fit's
        # silhouette, not the tracked contour
        sl_mask = None
        for j in others:
            part = lab == j
            c = extract_contour(part, offset=(x0, y0), step=1.0)
            if len(c) >= 8:
                parts.append(c)
                whole = (hand if whole is None else whole) | part
                if j in slivers:
                    sl_mask = part if sl_mask is None else sl_mask | part
        if len(contour) < 32:
            return View(
                blob=blob,
                mask=hand,
                origin=(x0, y0),
                parts=parts,
                whole=whole,
                gate=gate,
                slivers=sl_mask,
            )
        contour = resample_count(contour, cfg.contour_points)
        perim = float(np.hypot(*np.diff(np.vstack([contour, contour[:1]]), axis=0).T).sum())
        step = perim / len(contour)
        radius = self._tip_radius if tip_radius is None else tip_radius
        r_px = self._focal * radius / max(depth, 0.05)
        return View(
            blob=blob,
            mask=hand,
            origin=(x0, y0),
            contour=contour,
            tips=detect_fingertips(contour, r_px, step, cfg.fingertips),
            leaving=blob.touches_border(w, h, cfg.border_margin),
            roi=roi,
            parts=parts,
            whole=whole,
            gate=gate,
            slivers=sl_mask,
        )

    def palm_rim(self, view: View, depth: float, tip_radius: float | None = None) -> np.ndarray:
        """(N,) bool: contour samples on the palm (fingers cut away by an opening;
        ``tip_radius`` as in `region`)."""
        if view.mask is None or len(view.contour) == 0:
            return np.zeros(len(view.contour), bool)
        # fingers are at most ~2 tip radii wide: an opening twice that wide removes them
        radius = self._tip_radius if tip_radius is None else tip_radius
        rad = max(int(np.rint(1.4 * self._focal * radius / max(depth, 0.05))), 2)
        small = view.mask[::2, ::2].astype(np.uint8)
        rs = max(rad // 2, 1)
        palm = cv2.morphologyEx(small, cv2.MORPH_OPEN, self._kernel(rs))
        palm = cv2.dilate(palm, self._kernel(1))
        c = view.contour
        uv = ((c - np.asarray(view.origin)) / 2.0).round().astype(int)
        hh, ww = palm.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < ww) & (uv[:, 1] >= 0) & (uv[:, 1] < hh)
        on = np.zeros(len(c), bool)
        on[ok] = palm[uv[ok, 1], uv[ok, 0]] > 0
        return on

    def occluder(
        self, image: np.ndarray, view: View, frame: int, whole: bool = True
    ) -> np.ndarray | None:
        """(h, w) bool: pixels of the view's region that may hide the hand, or None.

        Non-skin pixels whose colour is not among the background colours (`palette`)
        form the occluder, opened so that the hand's own anti-aliased rim does not
        count; computed at half resolution. ``whole``: the hand with its parts (else the
        hand blob alone; its parts then count as occluder).
        """
        sil = view.silhouette if whole else view.mask
        if view.roi is None or sil is None:
            return None
        fg = _occluder_half(view.roi, sil, self.palette(image, frame))
        if fg is None:
            return None
        fg8 = cv2.morphologyEx(fg, cv2.MORPH_OPEN, self._kernel(1))
        if not fg8.any():
            return None
        h, w = sil.shape
        full = cv2.resize(
            fg8, (2 * fg8.shape[1], 2 * fg8.shape[0]), interpolation=cv2.INTER_NEAREST
        )
        return (full[:h, :w] > 0) & ~sil

    def adapt(self, view: View) -> None:
        """Adapt the skin model to the view's hand silhouette (its filled outline inside,
        the pixels beyond a margin outside)."""
        hand = view.silhouette
        if view.roi is None or hand is None:
            return
        ker = self._kernel(3)
        # the hand's filled outline: washed-out patches inside it are skin too
        hand8 = np.ascontiguousarray(hand).view(np.uint8)  # 0/1 bytes, no copy
        m8 = hand8.copy()
        cs, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if cs:
            cv2.drawContours(m8, [max(cs, key=cv2.contourArea)], -1, 1, -1)
        inner = cv2.erode(m8, ker, iterations=2).view(bool)  # 0/1 bytes
        outer = cv2.dilate(hand8, ker, iterations=3) == 0
        if view.gate is not None:  # the forearm beyond the wrist cut is skin too
            outer &= view.gate.hand_side(hand.shape, view.origin)
        self.skin.update(view.roi, inner, outer)

    def _kernel(self, radius: int) -> np.ndarray:
        ker = self._kernels.get(radius)
        if ker is None:
            ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
            self._kernels[radius] = ker
        return ker


@njit
def _occluder_cells(roi: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """(ceil(h/2), ceil(w/2)) uint8: 1 where the even-indexed pixel of ``roi`` (h, w, 3)
    uint8 has a colour (16 levels per channel, code r*256 + g*16 + b) that ``bg``
    (4096,) bool does not mark as background and is not on ``mask`` (h, w) bool."""
    h, w = mask.shape
    out = np.zeros(((h + 1) // 2, (w + 1) // 2), np.uint8)
    for y in range(0, h, 2):
        for x in range(0, w, 2):
            if mask[y, x]:
                continue
            code = (
                (np.int64(roi[y, x, 0]) >> 4) << 8
                | (np.int64(roi[y, x, 1]) >> 4) << 4
                | np.int64(roi[y, x, 2]) >> 4
            )
            if not bg[code]:
                out[y // 2, x // 2] = 1
    return out


def _occluder_half(roi: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray | None:
    """Half-resolution occluder candidates of a region (see `_occluder_cells`), or None
    when there are none."""
    fg = _occluder_cells(roi, mask, bg)
    return fg if cv2.countNonZero(fg) else None


_RING = 3
"""[px] width of the ring around a skin component searched for an object (`_borders_object`)."""
_RING_OBJECT = 0.25
"""The fraction of that ring (off skin) that must be an object for the component to
border one."""


def _borders_object(
    labels: np.ndarray,
    prob: np.ndarray,
    roi: np.ndarray,
    stat: np.ndarray,
    label: int,
    low: int,
    bg: np.ndarray,
) -> bool:
    """Whether skin component ``label`` of ``labels`` (h, w) (its stats row ``stat``:
    x, y, w, h, area) borders an object: at least `_RING_OBJECT` of the pixels within
    `_RING` [px] around it that are not skin (``prob`` (h, w) uint8 below ``low``) have
    a colour of ``roi`` (h, w, 3) that the palette ``bg`` (4096,) bool does not mark as
    background."""
    h, w = labels.shape
    x, y, bw, bh = (int(v) for v in stat[:4])
    xa, ya = max(x - _RING, 0), max(y - _RING, 0)
    xb, yb = min(x + bw + _RING, w), min(y + bh + _RING, h)
    comp = (labels[ya:yb, xa:xb] == label).view(np.uint8)
    k = 2 * _RING + 1
    ring = (cv2.dilate(comp, np.ones((k, k), np.uint8)) > 0) & (comp == 0)
    ring &= prob[ya:yb, xa:xb] < low
    n = int(ring.sum())
    if n == 0:
        return False
    px = roi[ya:yb, xa:xb][ring].astype(np.int64) >> 4
    code = px[:, 0] << 8 | px[:, 1] << 4 | px[:, 2]
    return float(np.mean(~bg[code])) >= _RING_OBJECT


def _greedy_groups(
    parts: list[Blob], min_root: float, joins: Callable[[int, int], bool]
) -> list[list[int]]:
    """Groups of ``parts`` (largest first), each a root followed by the parts it took:
    each blob of at least ``min_root`` [px^2] not taken yet takes every smaller part
    not taken yet that ``joins(root, part)``."""
    taken = [False] * len(parts)
    groups = []
    for i, big in enumerate(parts):
        if taken[i] or big.area < min_root:
            continue
        taken[i] = True
        group = [i]
        for j in range(i + 1, len(parts)):
            if not taken[j] and joins(i, j):
                taken[j] = True
                group.append(j)
        if len(group) > 1:
            groups.append(group)
    return groups


def _box_gap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    """Gap [px] between two boxes (u0, v0, w, h): the larger of the horizontal and
    vertical gaps, 0 when they overlap."""
    gx = max(b[0] - (a[0] + a[2]), a[0] - (b[0] + b[2]), 0)
    gy = max(b[1] - (a[1] + a[3]), a[1] - (b[1] + b[3]), 0)
    return float(max(gx, gy))


def _union_box(boxes: list[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    """The box (u0, v0, w, h) [px] around boxes (u0, v0, w, h)."""
    u0 = min(b[0] for b in boxes)
    v0 = min(b[1] for b in boxes)
    u1 = max(b[0] + b[2] for b in boxes)
    v1 = max(b[1] + b[3] for b in boxes)
    return (u0, v0, u1 - u0, v1 - v0)


def _merge_blobs(blobs: list[Blob]) -> Blob:
    """One blob with the pixel moments of the union of ``blobs`` (disjoint pixels),
    the box around them all and the first blob's label."""
    area = sum(b.area for b in blobs)
    c = np.sum([np.asarray(b.centroid) * b.area for b in blobs], axis=0) / area  # (2,)
    cov = np.zeros((2, 2))
    for b in blobs:
        ca, sa = np.cos(b.angle), np.sin(b.angle)
        r = np.array([[ca, -sa], [sa, ca]])
        own = r @ np.diag([(0.5 * b.a) ** 2, (0.5 * b.b) ** 2]) @ r.T  # a = 2 sqrt(l1)
        dc = np.asarray(b.centroid) - c
        cov += b.area * (own + np.outer(dc, dc))
    (cu, cv), a, bb, ang = ellipse_from_moments(
        area, area * c[0], area * c[1], cov[0, 0], cov[1, 1], cov[0, 1]
    )
    return Blob(area, (cu, cv), a, bb, ang, _union_box([b.bbox for b in blobs]), blobs[0].label)


__all__ = ["View", "ViewProcessor"]
