"""Tracks that start on one blob of two hands (`BimanualTracker`, `gap_split`): two
hand-sized ellipses joined by a thin neck of skin (fingertips touching, or two hands on
one object) are one blob of two hands' extent in both views; the blob is cut at the
neck, so both hands' tracks start on it, each on its own hand."""

from __future__ import annotations

import cv2
import numpy as np
from test_bimanual import RIG, SKIN, _frame

from handbridge.stereo import StereoFrame
from handbridge.vision.bimanual import BimanualTracker


def _joined(k: int, xs: tuple[float, float], z: float = 0.5) -> StereoFrame:
    """Frame ``k``: two 17 x 8 cm ellipses, level, at x = ``xs`` [m] and depth ``z``,
    joined by a 1.2 cm band of skin from centre to centre."""
    fr = _frame(k, [(xs[0], 0.0, z), (xs[1], 0.0, z)], (0.17, 0.08), 0)
    images = []
    for view, img in enumerate((fr.left, fr.right)):
        img = img.copy()
        uv = RIG.project(np.array([[xs[0], 0.0, z], [xs[1], 0.0, z]]))[view]
        ends = [(int(p[0]), int(p[1])) for p in uv]
        width = max(int(0.012 * RIG.left.fx / z), 1)
        cv2.line(img, ends[0], ends[1], tuple(int(c) for c in SKIN[0]), width)
        images.append(img)
    return StereoFrame(
        left=images[0], right=images[1], t_left=fr.t_left, t_right=fr.t_right, index=k
    )


def test_two_joined_hands_start_both_tracks_each_on_its_own_hand() -> None:
    """One blob (both views) holding both hands, moving apart 8 mm a frame and joined
    throughout: both tracks start on the first frame (before the cut: none starts on a
    blob of two hands' extent), keep their ids, and each slot's centre follows its own
    hand (hand 0, the user's left, at +x: the cameras face the user)."""
    # one blob in each view, its semi-major axis past two hands' extent at 0.5 m
    probe = BimanualTracker(RIG)
    first = _joined(0, (0.105, -0.105))
    for view, img in zip(probe._views, (first.left, first.right), strict=True):
        blobs = view.blobs(img, 1)
        assert len(blobs) == 1
        assert blobs[0].a * 0.5 > probe.config.assignment.start_extent * RIG.left.fx * 0.18
    tracker = BimanualTracker(RIG)
    ids = None
    for k in range(6):
        xs = (0.105 + 0.004 * k, -0.105 - 0.004 * k)
        tracker.observe(_joined(k, xs))
        now = (tracker.slots[0].track_id, tracker.slots[1].track_id)
        if ids is None:
            ids = now
        assert now == ids and min(ids) >= 0 and ids[0] != ids[1], k
        for s in (0, 1):
            centre = tracker.slots[s].centre
            assert abs(centre[0] - xs[s]) < 0.03 and abs(centre[2] - 0.5) < 0.03, (k, s)
