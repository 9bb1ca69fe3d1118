"""The two hands' shares of each view's skin blobs in one frame (step 2 of
`bimanual.BimanualTracker.observe`), and what each hand may not see of the other.

- `split_merged`: a blob holding both tracked hands' predicted centres shared out
  between them (at the gap or neck between them, else by their predictions; a blob one
  hand hides the other in is the front hand's);
- `split_wide`: a blob pair of two hands' extent in both views cut at its gap or neck
  in both views, tracked or not (two hands holding one object);
- `exclusion`: the other hand's pixels of one view, left out of a hand's region;
- `may_adapt`: whether the skin model may adapt this frame.

Units: pixels (full resolution unless named), metres.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from handbridge.vision.bimanual_config import BimanualConfig
from handbridge.vision.blob_split import (
    HandEllipse,
    Split,
    ViewHands,
    blob_pixels,
    full_mask,
    gap_split,
    keep_parts,
    split_blob,
)
from handbridge.vision.hand_assignment import Candidate, HandSlot
from handbridge.vision.tracker_config import TrackerConfig

if TYPE_CHECKING:
    from handbridge.vision.views import ViewProcessor


def split_merged(
    k: int,
    view: ViewHands,
    uvs: tuple[np.ndarray, np.ndarray] | None,
    slots: tuple[HandSlot, HandSlot],
    parts: ViewProcessor,
    config: BimanualConfig,
) -> bool:
    """Split view ``k``'s blob holding both tracked hands' predicted centres (see
    `blob_split`; ``uvs``: those centres (2, 2) [px] in each image, None while a
    hand is not tracked; ``parts``: the view's blob search, told the parts of a cut blob);
    True when one was split."""
    if (
        uvs is None
        or view.labels is None
        or not all(
            s.tracked and s.shapes[k] is not None and np.isfinite(s.centre).all() for s in slots
        )
    ):
        return False
    uv = uvs[k]  # (2, 2)
    if not np.isfinite(uv).all():
        return False
    homes = []
    for p in uv:
        inside = [
            j
            for j, b in enumerate(view.blobs)
            if HandEllipse.of_blob(b, b.centroid, 0.0).distance(np.array([p[0]]), np.array([p[1]]))[
                0
            ]
            <= 1.2
        ]
        homes.append(inside)
    common = [j for j in homes[0] if j in homes[1]]
    if not common:
        return False
    j = common[0]
    blob = view.blobs[j]
    shapes = [s.shapes[k] for s in slots]
    largest = max(float(b.area) for b in shapes if b is not None)
    depth = [s.depth if np.isfinite(s.depth) else float(s.centre[2]) for s in slots]
    ells = tuple(
        HandEllipse.of_blob(b, uv[i], depth[i])  # type: ignore[arg-type]
        for i, b in enumerate(shapes)
    )
    scale = float(config.tracker.detect_scale)
    others = view.others(j)
    pixels = blob_pixels(view.labels, blob, scale, others)  # found once for both splits
    gap = gap_split(view.labels, blob, scale, others, pixels=pixels)
    if gap is not None:
        # two hands side by side with a gap or neck between them: cut there when
        # each predicted centre lies nearer a share of its own
        near = [
            int(np.argmin([np.hypot(*(np.asarray(g.centroid) - p)) for g in gap.blobs]))  # type: ignore[union-attr]
            for p in uv
        ]
        if near[0] != near[1]:
            view.replace(j, gap.blobs[0], gap.blobs[1], gap.owner, True)  # type: ignore[arg-type]
            keep_parts(parts, gap.blobs)  # type: ignore[arg-type]
            return True
    split = split_blob(view.labels, blob, scale, ells, others, pixels)  # type: ignore[arg-type]
    a, b = split.blobs
    if blob.area < config.merge_growth * largest:
        # one hand hides the other: the blob is the front hand's, less the pixels
        # only the hidden hand's ellipse holds (its visible edge)
        front = 0 if depth[0] <= depth[1] else 1
        share = split.blobs[front]
        view.front[j] = front
        if share is not None:
            view.blobs = [*view.blobs[:j], share, *view.blobs[j + 1 :]]
            view.split[j] = (split.owner, front)
        return False
    if a is None or b is None:
        return False
    view.replace(j, a, b, split.owner, False)
    return True


def split_wide(
    views: list[ViewHands],
    cands: list[Candidate],
    length: float,
    focal: float,
    parts: tuple[ViewProcessor, ViewProcessor],
    config: BimanualConfig,
) -> bool:
    """The blobs of a stereo pair of two hands' extent in both views (semi-major
    axes above ``start_extent`` times the hand's length projected at the pair's
    depth, see `one_hand_extent`; areas within ``start_ratio``), neither split yet,
    cut at the gap or neck between the hands (`gap_split`) when both views' blobs
    have one: two hands holding one object, or touching at their ends, get blobs of
    their own (``length``: [m] the longer hand's; ``focal``: [px] the left camera's; ``parts``:
    the views' blob searches). True when a pair was cut."""
    if any(v.labels is None for v in views):
        return False
    acfg = config.assignment
    scale = float(config.tracker.detect_scale)
    cuts: list[tuple[int, int, Split, Split]] = []
    used: tuple[set[int], set[int]] = (set(), set())
    for c in sorted(cands, key=lambda c: c.cost):
        if c.ratio > acfg.start_ratio or c.left in used[0] or c.right in used[1]:
            continue
        wide = acfg.start_extent * focal * length  # [px m]
        blobs = (views[0].blobs[c.left], views[1].blobs[c.right])
        depth = max(float(c.centre[2]), 1e-3)
        if min(b.a for b in blobs) * depth <= wide or any(
            j in v.split or j in v.front for v, j in zip(views, (c.left, c.right), strict=True)
        ):
            continue
        gl = gap_split(views[0].labels, blobs[0], scale, views[0].others(c.left))  # type: ignore[arg-type]
        gr = gap_split(views[1].labels, blobs[1], scale, views[1].others(c.right))  # type: ignore[arg-type]
        if gl is None or gr is None or None in (*gl.blobs, *gr.blobs):
            continue
        used[0].add(c.left)
        used[1].add(c.right)
        cuts.append((c.left, c.right, gl, gr))
    # a cut shifts the blobs after it: the last blobs first
    for k in (0, 1):
        for jl, jr, gl, gr in sorted(cuts, key=lambda x: -x[k]):  # type: ignore[operator]
            j, g = (jl, gl) if k == 0 else (jr, gr)
            views[k].replace(j, g.blobs[0], g.blobs[1], g.owner, True)  # type: ignore[arg-type]
            keep_parts(parts[k], g.blobs)  # type: ignore[arg-type]
    return bool(cuts)


EXCLUDE_GROW = 1
"""[detection-scale px] the other hand's pixels grow this far into the cells that are not
this hand's (`exclusion`): its edge at full resolution spills past its cells at the
detection scale, and the skin left there would join this hand's silhouette as slivers
cut off by an object (the excluded pixels look like one); 0: not grown."""


def exclusion(
    view: ViewHands, mine: int, other: int | None, config: TrackerConfig, size: tuple[int, int]
) -> np.ndarray | None:
    """(H, W) bool: the other hand's pixels of one view (its blob, or its share of a
    split blob, grown by ``EXCLUDE_GROW`` into cells not this hand's), or None when
    there is none (``size``: the image's (W, H) [px])."""
    if view.labels is None:
        return None
    small: np.ndarray | None = None
    if mine in view.split:  # the other share of this hand's split blob
        owner, who = view.split[mine]
        small = owner == 1 - who
        own = owner == who
    else:
        own = view.labels == view.blobs[mine].label
    if other is not None and other in view.split and mine not in view.split:
        owner, who = view.split[other]
        small = owner == who
    elif other is not None and other not in view.split:
        gap = box_gap(view.blobs[mine].bbox, view.blobs[other].bbox)
        if gap <= 2 * config.roi_margin:  # within this hand's region
            theirs = view.labels == view.blobs[other].label
            small = theirs if small is None else small | theirs
    if small is None or not small.any():
        return None
    if EXCLUDE_GROW > 0:
        k = 2 * EXCLUDE_GROW + 1
        grown = cv2.dilate(small.view(np.uint8), np.ones((k, k), np.uint8)).view(bool)
        small = small | (grown & ~own)
    return full_mask(small, config.detect_scale, size)


def may_adapt(
    views: list[ViewHands], cands: list[Candidate], chosen: list[int], config: TrackerConfig
) -> bool:
    """Whether the hands may adapt the skin model this frame: both measured on
    blobs of their own (none split, none the front hand's), each with no other skin
    blob within a region margin of it in either image. A region holding skin that
    is not its hand's (the other hand beside it, or a second hand not yet found,
    inside its blob or next to it) would teach the model that skin is not skin."""
    if chosen[0] < 0 or chosen[1] < 0:
        return False
    m = 2 * config.roi_margin
    ca, cb = cands[chosen[0]], cands[chosen[1]]
    for k, v in enumerate(views):
        mine = {ca.left, cb.left} if k == 0 else {ca.right, cb.right}
        if mine & (set(v.split) | set(v.front)):
            return False
        for j in mine:
            for i, other in enumerate(v.blobs):
                if i != j and box_gap(v.blobs[j].bbox, other.bbox) <= m:
                    return False
    return True


def box_gap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> int:
    """Gap [px] between boxes (u0, v0, w, h): the larger of the gaps along u and v, 0
    when they overlap."""
    gu = max(b[0] - (a[0] + a[2]), a[0] - (b[0] + b[2]), 0)
    gv = max(b[1] - (a[1] + a[3]), a[1] - (b[1] + b[3]), 0)
    return max(gu, gv)


__all__ = ["box_gap", "exclusion", "may_adapt", "split_merged", "split_wide"]
