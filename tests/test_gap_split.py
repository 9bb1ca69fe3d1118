"""A blob of two hands side by side cut at the gap or neck between them (`gap_split`),
and the pixels of a blob grouped from parts (`blob_pixels`)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from handbridge.vision.blob_split import HandEllipse, blob_pixels, gap_split, split_blob
from handbridge.vision.blobs import find_blobs

SCALE = 4


def _labels(mask: np.ndarray) -> np.ndarray:
    _, lab = cv2.connectedComponents(mask, connectivity=8)
    return lab


def _hands(gap: int, neck: int = 0) -> np.ndarray:
    """(120, 200) uint8 at scale 4: two 30 x 40 px rectangles (hands, fingers down) ``gap``
    label px apart along u, joined by a bar ``neck`` px tall (0: none)."""
    m = np.zeros((120, 200), np.uint8)
    m[40:80, 50:80] = 1
    m[40:80, 80 + gap : 110 + gap] = 1
    if neck:
        m[58 : 58 + neck, 80 : 80 + gap] = 1
    return m


def _grouped(mask: np.ndarray, labels: np.ndarray) -> object:
    """The blob the views build from all of ``mask``'s parts (`views._merge_blobs`: the
    union's moments and box, the first part's label)."""
    union = cv2.dilate(mask, np.ones((1, 25), np.uint8))  # joined, for the moments
    whole = find_blobs(union, 10.0, scale=SCALE)[0]
    parts = find_blobs(mask, 10.0, scale=SCALE)
    first = int(labels[int(parts[0].centroid[1]) // SCALE, int(parts[0].centroid[0]) // SCALE])
    return replace(whole, area=float(mask.sum()) * SCALE * SCALE, label=first)


def test_parts_across_a_gap_are_cut_there_with_every_pixel_kept() -> None:
    mask = _hands(gap=12)
    labels = _labels(mask)
    assert labels.max() == 2  # two parts, one grouped blob
    blob = _grouped(mask, labels)
    vv, _ = blob_pixels(labels, blob, SCALE)
    assert len(vv) == mask.sum()  # both parts' pixels, not the first label's only
    split = gap_split(labels, blob, SCALE)
    assert split is not None
    a, b = split.blobs
    assert a is not None and b is not None
    # each share one rectangle: 30 x 40 label px, centred on it
    assert a.area == b.area == 30 * 40 * SCALE * SCALE
    centres = sorted([a.centroid[0], b.centroid[0]])
    assert abs(centres[0] - (64.5 * SCALE + 1.5)) < 1.0
    assert abs(centres[1] - (106.5 * SCALE + 1.5)) < 1.0
    assert ((split.owner >= 0) == (mask > 0)).all()


def test_a_blob_with_a_neck_is_cut_at_the_neck() -> None:
    mask = _hands(gap=10, neck=3)
    labels = _labels(mask)
    assert labels.max() == 1  # one component
    blob = find_blobs(mask, 10.0, scale=SCALE)[0]
    split = gap_split(labels, blob, SCALE)
    assert split is not None
    a, b = split.blobs
    assert a is not None and b is not None
    # the cut falls within the neck: each share holds one rectangle and part of it
    assert abs(a.area - b.area) <= 3 * 10 * SCALE * SCALE
    assert min(a.area, b.area) >= 30 * 40 * SCALE * SCALE


def test_one_hand_and_two_overlapping_hands_are_not_cut() -> None:
    one = np.zeros((120, 200), np.uint8)
    cv2.ellipse(one, (100, 60), (50, 20), 0.0, 0.0, 360.0, 1, -1)  # no neck anywhere
    overlapping = _hands(gap=-10)  # one block: the overlap leaves no neck
    for mask in (one, overlapping):
        labels = _labels(mask)
        blob = find_blobs(mask, 10.0, scale=SCALE)[0]
        assert gap_split(labels, blob, SCALE) is None


def test_a_neighbouring_blob_in_the_box_is_no_part() -> None:
    mask = _hands(gap=12)
    labels = _labels(mask)
    blob = _grouped(mask, labels)
    # a third blob inside the grouped blob's box, listed on its own
    extra = mask.copy()
    extra[82:90, 60:100] = 1
    lab3 = _labels(extra)
    third = int(lab3[85, 80])
    first = int(lab3[int(blob.centroid[1]) // SCALE, 60])
    blob = replace(blob, label=first)
    vv, _ = blob_pixels(lab3, blob, SCALE, others={third})
    assert len(vv) == mask.sum()


def test_split_blob_shares_all_of_a_grouped_blob() -> None:
    mask = _hands(gap=12)
    labels = _labels(mask)
    blob = _grouped(mask, labels)
    c0 = np.array([64.5 * SCALE + 1.5, 59.5 * SCALE + 1.5])
    c1 = np.array([106.5 * SCALE + 1.5, 59.5 * SCALE + 1.5])
    r = 25.0 * SCALE
    split = split_blob(
        labels, blob, SCALE, (HandEllipse(c0, r, r, 0.0, 0.5), HandEllipse(c1, r, r, 0.0, 0.6))
    )
    a, b = split.blobs
    assert a is not None and b is not None
    assert a.area + b.area == blob.area
