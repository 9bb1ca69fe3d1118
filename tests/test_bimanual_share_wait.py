"""A lost hand whose cold search steps keep missing on its share of a blob merged with
the other, fitted hand waits while it stays there (``BimanualConfig.share_misses``):
crossing seed 74 (0.19 / 0.17 m hands, clutter), where the left hand loses its fit as
the hands merge (frame 10) and its cold steps on its share miss by 0.9-4.8 px through
frame 15 (with the usual bound on a share's warm fit, ``share_rms_px`` 0: the looser one
keeps the hand through frame 11, `test_bimanual_share_fit`); no benchmark uses this
seed."""

from __future__ import annotations

from typing import Any

import pytest
from test_bimanual import RIG

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker

LENGTHS = (0.19, 0.17)


def _run(share_misses: int, frames: int = 17) -> tuple[list[int], list[str]]:
    """Per frame of crossing seed 74, how many cold search steps slot 0 ran, and which
    hands were reported ("LR", "L-", ...)."""
    models = (HandModel.default("left", LENGTHS[0]), HandModel.default("right", LENGTHS[1]))
    tracker = BimanualTracker(
        RIG, BimanualConfig(share_misses=share_misses, share_rms_px=0.0), models=models
    )
    fit = tracker.trackers[0]._fit
    assert fit is not None
    steps: list[int] = []
    step = fit.cold_step

    def recorded(*a: Any, **kw: Any) -> Any:
        steps[-1] += 1
        return step(*a, **kw)

    fit.cold_step = recorded  # type: ignore[method-assign]
    cfg = RenderConfig(
        sequence="crossing", frames=frames, seed=74, hand_lengths=LENGTHS, background="clutter"
    )
    found = []
    with BimanualSource(cfg) as src:
        for fr in src:
            steps.append(0)
            obs = tracker.observe(fr.without_truth())
            hands = zip("LR", obs.hands, strict=True)
            found.append("".join(c if h.has_hand else "-" for c, h in hands))
    return steps, found


def test_misses_on_a_share_beside_a_fitted_hand_stop_the_search() -> None:
    """Two missed steps on the share (frames 10-11), then none while the right hand's
    fit holds on the merged blob (frames 12-16); without the setting the left hand
    searches on every frame 10-15. The same hands are reported on every frame."""
    waits, found = _run(2)
    always, found_always = _run(0)
    assert sum(always[10:16]) == 6, always
    assert waits[10:12] == [1, 1] and sum(waits[12:17]) == 0, waits
    assert found == found_always


def test_bad_share_misses_is_named() -> None:
    with pytest.raises(ConfigError, match="share_misses"):
        BimanualConfig(share_misses=-1)
