"""The names of the interchangeable methods a user picks between: one source each.

Every stage that offers a choice of method takes one of these `Literal` names, and every
validator, CLI option and config loader lists the valid ones from the tuples here.
"""

from __future__ import annotations

from typing import Final, Literal, get_args

MatchMethod = Literal["dtw", "icp"]
"""Stereo contour matching (`handbridge.vision.matching`): dynamic time warping along
epipolar lines, or the affine-ICP baseline."""

MATCH_METHODS: Final[tuple[MatchMethod, ...]] = get_args(MatchMethod)
"""The valid `MatchMethod` names, in order."""

RetargetMethod = Literal["fingertip", "joint_map", "gripper"]
"""Retargeting onto a robot (`handbridge.retarget`): fingertip positions (IK), human joint
angles mapped linearly, or a parallel gripper's opening from the pinch aperture."""

RETARGET_METHODS: Final[tuple[RetargetMethod, ...]] = get_args(RetargetMethod)
"""The valid `RetargetMethod` names, in order."""

__all__ = ["MATCH_METHODS", "RETARGET_METHODS", "MatchMethod", "RetargetMethod"]
