"""A tracked hand's warm fit on its share of a blob merged with the other hand holds to
a looser bound (``BimanualConfig.share_rms_px``): crossing seed 74 (0.19 / 0.17 m
hands, clutter), where the split of the merged blob gives the left (front) hand's share
in the right image some 800 px of the right hand from frame 8, and its warm fits there
miss the 0.5 px bound; no benchmark uses this seed."""

from __future__ import annotations

import numpy as np
import pytest
from test_bimanual import RIG

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker

LENGTHS = (0.19, 0.17)


def _run(share_rms_px: float, frames: int = 17) -> tuple[list[bool], list[float]]:
    """Per frame of crossing seed 74: whether the left hand was reported, and its
    wrist's distance to the true one [m] (nan where not reported)."""
    models = (HandModel.default("left", LENGTHS[0]), HandModel.default("right", LENGTHS[1]))
    tracker = BimanualTracker(RIG, BimanualConfig(share_rms_px=share_rms_px), models=models)
    cfg = RenderConfig(
        sequence="crossing", frames=frames, seed=74, hand_lengths=LENGTHS, background="clutter"
    )
    found: list[bool] = []
    off: list[float] = []
    with BimanualSource(cfg) as src:
        for fr in src:
            hand = tracker.observe(fr.without_truth()).hands[0]
            found.append(bool(hand.has_hand))
            truth = fr.truth.hands[0].wrist_pose_left[:3, 3]
            d = np.linalg.norm(np.asarray(hand.palm_pose)[:3, 3] - truth)
            off.append(float(d) if hand.has_hand else float("nan"))
    return found, off


def test_the_front_hand_is_found_on_its_share_of_the_merged_blob() -> None:
    """With the usual bound the left hand is lost from frame 8 (merged with the right
    one); with the share's bound it is reported on frames 8-9 too, its wrist within 1 cm
    of the truth on every frame, and on every frame the usual bound reports it."""
    found, off = _run(1.3)
    usual, _ = _run(0.0)
    assert not any(usual[8:10]), usual
    assert all(found[8:10]), found
    assert all(f for f, u in zip(found, usual, strict=True) if u), (found, usual)
    assert np.nanmax(off) < 0.01, off


def test_bad_share_rms_px_is_named() -> None:
    with pytest.raises(ConfigError, match="share_rms_px"):
        BimanualConfig(share_rms_px=-0.1)
