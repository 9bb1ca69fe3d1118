"""The other hand's pixels a hand's region leaves out (`bimanual_blobs.exclusion`):
grown one detection-scale pixel into the cells that are not this hand's, so that the
other hand's edge at full resolution leaves no slivers in this hand's silhouette."""

from __future__ import annotations

import numpy as np

from handbridge.vision import bimanual_blobs
from handbridge.vision.bimanual_blobs import exclusion
from handbridge.vision.blob_split import ViewHands
from handbridge.vision.blobs import Blob
from handbridge.vision.tracker_config import TrackerConfig

CFG = TrackerConfig()
S = CFG.detect_scale
SIZE = (40 * S, 30 * S)  # (W, H) [px]


def _view() -> ViewHands:
    """Two blobs side by side at the detection scale: this hand's (label 1, columns
    5-14) and the other's (label 2, columns 16-25), one empty column between."""
    labels = np.zeros((30, 40), np.int32)
    labels[5:25, 5:15] = 1
    labels[5:25, 16:26] = 2
    blobs = [_blob(5, 1), _blob(16, 2)]
    return ViewHands(blobs, labels)


def _blob(u0: int, label: int) -> Blob:
    """A blob of 10 x 20 detection-scale pixels from column ``u0``, row 5."""
    box = (u0 * S, 5 * S, 10 * S, 20 * S)
    centre = ((u0 + 5.0) * S, 15.0 * S)
    return Blob(200.0 * S * S, centre, 10 * S, 20 * S, 0.0, box, label)


def test_the_other_hands_pixels_grow_into_the_gap_not_into_this_hand() -> None:
    out = exclusion(_view(), 0, 1, CFG, SIZE)
    assert out is not None and out.shape == (SIZE[1], SIZE[0])
    rows = slice(10 * S, 20 * S)
    assert out[rows, 16 * S : 26 * S].all()  # the other hand
    assert out[rows, 15 * S : 16 * S].all()  # the gap beside it: its edge may lie there
    assert not out[rows, 5 * S : 15 * S].any()  # never this hand's own cells
    assert out[rows, 26 * S : 27 * S].all() and not out[rows, 27 * S :].any()  # one cell


def test_not_grown_with_the_setting_off(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(bimanual_blobs, "EXCLUDE_GROW", 0)
    out = exclusion(_view(), 0, 1, CFG, SIZE)
    assert out is not None
    assert not out[:, 15 * S : 16 * S].any() and out[10 * S, 16 * S]
