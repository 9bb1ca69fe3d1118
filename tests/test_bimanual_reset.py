"""A two-hand tracker after `BimanualTracker.reset` (`BimanualPipeline.reset` calls it)
tracks as a new one: its hands' warm fits are still retried on the hand blob alone
(`FitDriver.alone_retry`, a setting of the tracker, not state that a reset forgets).
Handover seed 41 (0.19 / 0.17 m hands, plain), as `test_bimanual_alone_retry`."""

from __future__ import annotations

import numpy as np
from test_bimanual import RIG

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualTracker

LENGTHS = (0.19, 0.17)


def test_a_reset_tracker_tracks_the_frames_as_a_new_one() -> None:
    """Frames 0-15 tracked, the tracker reset, the same frames tracked again: the same
    hands on every frame, the same palms. Before, a reset turned the retry off: the left
    hand was reported on 15 frames the first time and on 6 the second."""
    models = (HandModel.default("left", LENGTHS[0]), HandModel.default("right", LENGTHS[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="handover", frames=16, seed=41, hand_lengths=LENGTHS, background="plain"
    )
    with BimanualSource(cfg) as src:
        frames = [fr.without_truth() for fr in src]
    found, palms = [], []
    for _ in range(2):
        obs = [tracker.observe(fr).hands for fr in frames]
        found.append([[h.has_hand for h in o] for o in obs])
        palms.append(np.array([[h.palm_pose[:3, 3] for h in o] for o in obs]))
        tracker.reset()
    assert sum(f[0] for f in found[0]) >= 13
    assert found[1] == found[0]
    assert np.allclose(palms[1], palms[0], atol=1e-9, equal_nan=True)
