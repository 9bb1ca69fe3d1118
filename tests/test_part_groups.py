"""Skin parts grouped per hand (`part_groups`): two hands holding one bar side by side
keep their own fingers below it, where the greedy grouping gave the larger palm both
hands' fingers."""

from __future__ import annotations

import cv2
import numpy as np
from test_bimanual import RIG, SKIN

from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.blobs import Blob
from handbridge.vision.part_groups import group_by_hand, part_gap

BAR = (200, 60, 20)  # BGR: a blue bar, neither skin nor the background's colour


def _bar_image() -> tuple[np.ndarray, float, float]:
    """A left image of two palms above a bar, each with three fingers below it (eight
    parts: `blobs_from_components` keeps eight); the left palm is the larger. Returns
    it and the two hands' areas [px^2]."""
    w, h = RIG.left.width, RIG.left.height
    img = np.full((h, w, 3), (60, 90, 40), np.uint8)
    cv2.rectangle(img, (170, 200), (450, 239), BAR, -1)
    areas = [0.0, 0.0]
    palms = ((190, 309), (334, 433))  # (u0, u1) of each palm, v 150-199
    for k, (u0, u1) in enumerate(palms):
        cv2.rectangle(img, (u0, 150), (u1, 199), SKIN[0], -1)
        areas[k] += (u1 - u0 + 1) * 50.0
        step = (u1 - u0 + 1) // 3
        for f in range(3):
            fu = u0 + 4 + f * step
            cv2.rectangle(img, (fu, 240), (fu + 11, 299), SKIN[0], -1)
            areas[k] += 12 * 60.0
    return img, areas[0], areas[1]


def test_two_hands_on_one_bar_keep_their_own_fingers() -> None:
    """Each palm's blob is merged with its own three fingers (areas within 10 % of each
    hand's skin), not the larger palm with all six. Before, the larger palm took the
    other hand's fingers too (its blob some 1.4x its hand's skin, the other palm's
    blob alone)."""
    img, area_a, area_b = _bar_image()
    tracker = BimanualTracker(RIG)
    blobs = tracker.trackers[0].views[0].blobs(img, 1)
    assert len(blobs) == 2
    by_u = sorted(blobs, key=lambda b: b.centroid[0])
    for blob, area in zip(by_u, (area_a, area_b), strict=True):
        assert abs(blob.area - area) < 0.1 * area, (blob.area, area)


def test_greedy_grouping_without_the_setting() -> None:
    """``group_per_hand=False``: the one-hand grouping, the larger palm with all six
    fingers (the other palm alone)."""
    img, area_a, area_b = _bar_image()
    tracker = BimanualTracker(RIG, BimanualConfig(group_per_hand=False))
    blobs = tracker.trackers[0].views[0].blobs(img, 1)
    big = max(blobs, key=lambda b: b.area)
    assert big.area > area_a + 0.5 * (area_b - 5000.0)


def _blob(u0: int, v0: int, w: int, h: int) -> Blob:
    return Blob(float(w * h), (u0 + 0.5 * w, v0 + 0.5 * h), w, h, 0.0, (u0, v0, w, h), 0)


def test_a_part_joins_the_nearest_root_that_takes_it() -> None:
    parts = [
        _blob(0, 0, 100, 50),  # root 0
        _blob(130, 0, 80, 50),  # root 1 (nothing takes it: a gap, not an object)
        _blob(150, 90, 12, 40),  # below root 1
        _blob(10, 90, 12, 40),  # below root 0
        _blob(300, 300, 10, 10),  # out of everyone's reach
    ]
    assert part_gap(parts[1], parts[2]) < part_gap(parts[0], parts[2])

    def joins(i: int, j: int) -> bool:
        return j in (2, 3)

    assert group_by_hand(parts, 1000.0, joins) == [[0, 3], [1, 2]]
    # a root that does not take the part: it goes to the next nearest
    assert group_by_hand(parts, 1000.0, lambda i, j: i == 0 and j in (2, 3)) == [[0, 2, 3]]
    # too small to be a root: parts only
    assert group_by_hand(parts, 1e6, joins) == []


def test_a_piece_beside_a_root_that_does_not_take_it_goes_to_no_other_root() -> None:
    """A fingertip split off the right-hand blob by a sliver of background (4 px between
    the boxes, no object: that root does not take it) is not the far hand's, though an
    object lies between it and that hand (before, the far hand took it, and its
    silhouette spanned both hands); 40 px away it still goes to the next nearest."""
    far = _blob(0, 0, 120, 140)  # the other hand's blob, the larger
    near = _blob(240, 30, 84, 104)
    piece = _blob(220, 30, 16, 16)  # 4 px left of ``near``
    assert part_gap(near, piece)[0] == 4.0

    def joins(i: int, j: int) -> bool:  # an object lies only between it and the far root
        return (i, j) == (0, 2)

    assert group_by_hand([far, near, piece], 1000.0, joins) == []
    apart = _blob(180, 30, 16, 16)  # 44 px left of ``near``: not its piece
    assert group_by_hand([far, near, apart], 1000.0, joins) == [[0, 2]]


def test_a_hand_cut_by_the_bar_keeps_its_fingers_when_its_palm_is_the_smaller_piece() -> None:
    """One hand holds the bar's end (its fingers below the bar the larger piece, its palm
    above it), the other hand reaches the bar's far end: the fingers go with their own
    palm, 16 px above them across the bar, not to the other hand 100 px away across the
    bar (handover 72: before, the other hand took the fingers and the palm alone, a
    hand's fifth of skin, was fitted 86 mm off its hand in every frame it was found)."""
    other = _blob(420, 156, 124, 152)  # the other hand, whole
    fingers = _blob(224, 232, 96, 64)
    palm = _blob(244, 180, 68, 36)
    assert part_gap(palm, fingers) < part_gap(other, fingers)

    def joins(i: int, j: int) -> bool:  # the bar lies between the fingers and either
        return (i, j) in ((0, 1), (1, 2))

    assert group_by_hand([other, fingers, palm], 1500.0, joins) == [[1, 2]]
    # a piece too small to be a hand's root still joins the nearest root that takes it
    assert group_by_hand([other, fingers, palm], 7000.0, joins) == [[0, 1]]
