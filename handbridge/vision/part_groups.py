"""Skin parts grouped per hand: each part cut off a hand by an object joins the hand
nearest it, not the largest hand that reaches it.

A hand holding a bar shows in an image as its palm above the bar and its fingers below
it, each a skin part of its own. With one hand in view, the greedy grouping of
`views.ViewProcessor` (each part joins the largest blob that reaches it across an
object) puts them together. With two hands holding one bar side by side, the largest
palm reaches the other hand's fingers below the bar too, and takes them: which palm is
the largest differs between the two views, so the two views' groups differ in area and
no track starts on them. Here every part (smaller than the hand it joins) goes to the
nearest of the groups' roots that reaches it (`group_by_hand`); with one root in reach
the groups are the greedy ones. A part large enough to be a root that has a smaller
part of its own nearer it than that root, across the object, is a root itself (a hand
holding the bar's end, its fingers below the bar the larger piece and its palm above
it: the other hand across the bar would take the fingers and leave the palm alone).

Nearness is the gap between the part's box and the root's box (a finger below a palm
lies within the palm's columns: its gap is the bar's width; below the other palm it is
the distance across), ties (both boxes overlapped along one axis) by centroid distance.
A part whose box lies within ``TOUCH_PX`` of a root that does not take it (nothing but
a sliver of shadow or background between them, no object: a piece of that hand, a
fingertip split off its blob) goes to no other root: with two hands in view, the
other hand across an object would take it, and its silhouette would hold a piece of
this one (on the tuning renders the far hand's warm fit then missed by 18-25 px on
every other frame, a cold step refitting it between).
Units: pixels.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from handbridge.vision.blobs import Blob

TOUCH_PX = 8.0
"""[px] a part whose box lies this near a root's box that does not take it is no other
root's (a piece of that hand: `group_by_hand`)."""


def group_by_hand(
    parts: Sequence[Blob], min_root: float, joins: Callable[[int, int], bool]
) -> list[list[int]]:
    """Groups of ``parts`` (largest first), each a root followed by the parts it took.

    Args:
        parts: the view's skin parts, largest first.
        min_root: [px^2] the smallest area of a root (a hand's blob).
        joins: ``joins(i, j)``: whether part ``j`` may join root ``i`` (``i < j``; within
            reach, an object between them).

    Returns:
        Index lists, one per root with at least one part: ``[root, part, ...]``. A part
        goes to the nearest root (`part_gap`) among the earlier, larger ones that are
        roots and take it, unless a nearer one within ``TOUCH_PX`` does not take it
        (a piece of that hand); a part no root takes is a root itself when it is large
        enough.
    """
    roots: list[int] = []
    members: dict[int, list[int]] = {}
    for j, b in enumerate(parts):
        near = sorted((part_gap(parts[i], b), i) for i in roots)
        owner = None
        for gap, i in near:
            if joins(i, j):
                owner = i
                break
            if gap[0] <= TOUCH_PX:  # beside a root that does not take it: its piece
                break
        if owner is not None and b.area >= min_root and _has_own_piece(parts, j, owner, joins):
            owner = None  # a hand cut by the object, its other piece beside it: a root
        if owner is not None:
            members[owner].append(j)
        elif b.area >= min_root:
            roots.append(j)
            members[j] = []
    return [[i, *members[i]] for i in roots if members[i]]


def _has_own_piece(
    parts: Sequence[Blob], j: int, owner: int, joins: Callable[[int, int], bool]
) -> bool:
    """Whether a smaller part after ``j`` lies nearer ``j`` than root ``owner`` does
    (`part_gap`) and nearer ``j`` than ``owner``, and may join ``j``: ``j`` is then
    one piece of a hand the object cuts (its fingers below a bar, its palm above it),
    not a piece of ``owner``'s hand across the object."""
    reach = part_gap(parts[owner], parts[j])
    for k in range(j + 1, len(parts)):
        to_j = part_gap(parts[j], parts[k])
        if to_j < reach and to_j < part_gap(parts[owner], parts[k]) and joins(j, k):
            return True
    return False


def part_gap(root: Blob, part: Blob) -> tuple[float, float]:
    """How far ``part`` lies from ``root``: (the Euclidean gap [px] between their boxes,
    the distance [px] between their centroids), compared in that order."""
    a, b = root.bbox, part.bbox
    gx = max(b[0] - (a[0] + a[2]), a[0] - (b[0] + b[2]), 0)
    gy = max(b[1] - (a[1] + a[3]), a[1] - (b[1] + b[3]), 0)
    dc = np.subtract(root.centroid, part.centroid)
    return (float(np.hypot(gx, gy)), float(np.hypot(dc[0], dc[1])))


__all__ = ["group_by_hand", "part_gap"]
