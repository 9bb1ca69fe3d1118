"""The loop (`handbridge.pipeline`) with a hand profile or the online size estimate."""

from __future__ import annotations

import pytest
from conftest import require_menagerie

from handbridge.errors import HandProfileError
from handbridge.hand import HandModel
from handbridge.hand.stage import HandIK
from handbridge.pipeline import LoopConfig, build_loop
from handbridge.render.source import SyntheticSource


def test_loop_config_round_trips_the_hand_shape() -> None:
    cfg = LoopConfig(hand_length=0.2, finger_scales=(1.0, 1.1, 1.0, 0.95, 1.0), estimate_size=True)
    back = LoopConfig.from_record(cfg.to_record())
    assert back == cfg and isinstance(back.finger_scales, tuple)
    model = cfg.profile().model()
    assert model.hand_length == 0.2
    assert model.link_lengths[1, 0] == pytest.approx(
        1.1 * HandModel.default(hand_length=0.2).link_lengths[1, 0]
    )
    with pytest.raises(HandProfileError, match=r"finger scale of the thumb must lie in"):
        LoopConfig(finger_scales=(2.0, 1.0, 1.0, 1.0, 1.0))
    # a capture recorded before these fields still loads
    old = cfg.to_record()
    del old["finger_scales"], old["estimate_size"]
    assert LoopConfig.from_record(old).estimate_size is False


def test_hand_ik_follows_a_new_model() -> None:
    ik = HandIK(HandModel.default())
    bigger = HandModel.default(hand_length=0.21)
    ik.set_model(bigger)
    assert ik.model("right") is bigger
    assert ik.model("left").hand_length == pytest.approx(0.21)


def test_loop_measures_the_hand_and_the_ik_uses_the_tracker_model() -> None:
    require_menagerie()
    loop = build_loop(LoopConfig(estimate_size=True, simulate=False))
    source = SyntheticSource(
        rig=loop.rig, sequence="waving", frames=8, hand_length=0.16, seed=24, masks=False
    )
    loop.pipeline(source).run_all()
    assert abs(loop.tracker.model.hand_length / 0.16 - 1.0) < 0.02
    assert loop.ik.model("right") is loop.tracker.model
