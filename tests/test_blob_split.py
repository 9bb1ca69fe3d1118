"""Two hands in one blob: the split's shares, the overlap to the nearer hand."""

from __future__ import annotations

import cv2
import numpy as np

from handbridge.vision.blob_split import HandEllipse, full_mask, split_blob
from handbridge.vision.blobs import find_blobs

SCALE = 4


def _two_discs(c0: tuple[int, int], c1: tuple[int, int], r: int) -> np.ndarray:
    """(120, 160) uint8 labels at scale 4 of two discs of radius ``r`` [label px]."""
    m = np.zeros((120, 160), np.uint8)
    cv2.circle(m, c0, r, 1, -1)
    cv2.circle(m, c1, r, 1, -1)
    return m


def _labels(mask: np.ndarray) -> np.ndarray:
    _, lab = cv2.connectedComponents(mask, connectivity=8)
    return lab


def test_touching_discs_split_at_their_centres() -> None:
    mask = _two_discs((60, 60), (95, 60), 18)  # overlapping: one blob
    labels = _labels(mask)
    blobs = find_blobs(mask, 10.0, scale=SCALE)
    assert len(blobs) == 1
    blob = blobs[0]
    full = lambda c: (c[0] * SCALE + 1.5, c[1] * SCALE + 1.5)  # noqa: E731
    r_px = 18 * SCALE
    hands = (
        HandEllipse(np.array(full((60, 60))), r_px, r_px, 0.0, 0.5),
        HandEllipse(np.array(full((95, 60))), r_px, r_px, 0.0, 0.6),
    )
    split = split_blob(labels, blob, SCALE, hands)
    a, b = split.blobs
    assert a is not None and b is not None
    # each share centred near its own disc (the overlap lens pulls toward the middle)
    assert abs(a.centroid[0] - full((60, 60))[0]) < 0.25 * r_px
    assert abs(b.centroid[0] - full((95, 60))[0]) < 0.25 * r_px
    assert a.centroid[0] < b.centroid[0]
    # hand 0 is in front: it takes the overlap, so its share is the larger
    assert split.overlap > 0
    assert a.area > b.area
    assert abs(a.area + b.area - blob.area) < 1e-6
    own = split.owner
    assert set(np.unique(own).tolist()) == {-1, 0, 1}
    assert (own[mask == 0] == -1).all()


def test_overlap_goes_to_the_nearer_hand_either_way() -> None:
    mask = _two_discs((60, 60), (80, 60), 18)
    labels = _labels(mask)
    blob = find_blobs(mask, 10.0, scale=SCALE)[0]
    centres = [np.array([60 * SCALE + 1.5, 241.5]), np.array([80 * SCALE + 1.5, 241.5])]
    r = 18.0 * SCALE
    front0 = split_blob(
        labels,
        blob,
        SCALE,
        (HandEllipse(centres[0], r, r, 0.0, 0.4), HandEllipse(centres[1], r, r, 0.0, 0.7)),
    )
    front1 = split_blob(
        labels,
        blob,
        SCALE,
        (HandEllipse(centres[0], r, r, 0.0, 0.7), HandEllipse(centres[1], r, r, 0.0, 0.4)),
    )
    # the middle of the lens where the discs overlap (inside both ellipses)
    cols = np.abs(np.arange(160)[None, :] - 70) <= 2
    rows = np.abs(np.arange(120)[:, None] - 60) <= 12
    mid = (labels == blob.label) & cols & rows
    assert mid.sum() > 50
    assert (front0.owner[mid] == 0).all()
    assert (front1.owner[mid] == 1).all()


def test_full_mask_is_the_label_pixels_at_full_resolution() -> None:
    small = np.zeros((3, 4), bool)
    small[1, 2] = True
    big = full_mask(small, 4, (15, 11))  # sizes not a multiple of the scale
    assert big.shape == (11, 15)
    assert big[4:8, 8:12].all() and big.sum() == 16
