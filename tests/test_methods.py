"""handbridge.methods: one source for the method names every stage and option lists."""

from __future__ import annotations

from typing import get_args

from handbridge import methods
from handbridge.pipeline import LoopConfig
from handbridge.retarget import config as retarget_config
from handbridge.vision import matching


def test_method_names() -> None:
    assert methods.MATCH_METHODS == ("dtw", "icp")
    assert methods.RETARGET_METHODS == ("fingertip", "joint_map", "gripper")


def test_stages_use_the_single_source() -> None:
    assert matching.METHODS is methods.MATCH_METHODS
    assert get_args(matching.Method) == methods.MATCH_METHODS
    assert get_args(retarget_config.Method) == methods.RETARGET_METHODS
    assert LoopConfig(method="icp").method == "icp"
