"""A two-hand tracker's warm fit that the hand with its parts rejects is fitted again
on the hand blob alone (`FitDriver.alone_retry`), as the cold search that found the
hand fitted it: handover seed 41 (0.19 / 0.17 m hands, plain), the left hand's
pieces grouped with it as its parts."""

from __future__ import annotations

import numpy as np
from test_bimanual import RIG

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualTracker


def test_a_hand_found_on_its_blob_alone_is_fitted_on_from_it() -> None:
    """Frames 1-15: the left hand is reported with an accepted fit within 2 cm of its
    own wrist on at least 13 of them, and never elsewhere. Before (with pieces
    grouped with the hand as its parts), each accepted cold fit (on the
    blob alone, 0.16 px) was followed by two warm fits rejected on the hand with its
    parts (1.1-1.3 px): the hand was reported on 5 of those frames, and on one more
    from a held palm 6 cm off."""
    lengths = (0.19, 0.17)
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="handover", frames=16, seed=41, hand_lengths=lengths, background="plain"
    )
    found = 0
    with BimanualSource(cfg) as src:
        for k, fr in enumerate(src):
            o = tracker.observe(fr.without_truth()).hands[0]
            if k == 0 or not o.has_hand:
                continue
            wrist = fr.truth.hands[0].wrist_pose_left[:3, 3]
            assert "model_fitted" in o.flags, k
            assert np.linalg.norm(np.asarray(o.palm_pose)[:3, 3] - wrist) < 0.02, k
            found += 1
    assert found >= 13, found
