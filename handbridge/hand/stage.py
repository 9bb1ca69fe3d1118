"""The human IK stage of the pipeline: observed tips and palm -> `HandPose`.

`HandIK` is the `handbridge.pipeline.PoseSolver` of the default loop; `solve_pose` is the
plain per-observation IK of the tools that need no memory across frames.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from handbridge.hand.joints import TIP_INDICES

if TYPE_CHECKING:
    from handbridge.hand.model import HandModel
    from handbridge.hand.pose import HandPose


class HandIK:
    """The human IK stage: `HandModel.inverse` on the observed tips and palm.

    A tip not seen this frame (and never predicted: NaN) is taken from the previous pose,
    moved with the palm; with no previous pose, from the neutral pose. The previous pose
    also picks among equivalent IK roots, which keeps the angles continuous.

    Args:
        model: the `HandModel` (its side is used for observations of that side; the
            mirror for the other side).
    """

    def __init__(self, model: Any):
        self._models = {
            model.side: model,
            ("left" if model.side == "right" else "right"): model.mirror(),
        }
        self._previous: dict[str, Any] = {}

    def reset(self) -> None:
        """Forget the previous poses."""
        self._previous.clear()

    def set_model(self, model: Any) -> None:
        """Solve with ``model`` (e.g. the tracker's, rescaled to the measured hand) from
        now on; the previous poses are kept (they pick IK roots)."""
        if self._models.get(model.side) is model:
            return
        other = "left" if model.side == "right" else "right"
        self._models = {model.side: model, other: model.mirror()}

    def model(self, side: str) -> Any:
        """The hand model used for a side."""
        return self._models[side]

    def solve(self, observation: Any) -> Any:
        """The `HandPose` of an observation, or None when it holds no hand."""
        if not observation.has_hand:
            return None
        palm = np.asarray(observation.palm_pose, dtype=float)
        if not np.isfinite(palm).all():
            return None
        side = observation.side
        model = self._models[side]
        tips = np.array(observation.tips, dtype=float)
        missing = ~np.isfinite(tips).all(axis=1)
        previous = self._previous.get(side)
        if missing.all():
            return None
        if missing.any():
            angles = previous.angles if previous is not None else model.neutral_pose().angles
            hand_tips = model.forward_hand(angles)[list(TIP_INDICES)]
            tips[missing] = hand_tips[missing] @ palm[:3, :3].T + palm[:3, 3]
        pose = model.inverse(tips, palm, previous=previous)
        self._previous[side] = pose
        return pose


def solve_pose(model: HandModel, obs: Any, previous: HandPose | None = None) -> HandPose | None:
    """The IK pose of an observation, or None without a hand / palm pose / tips."""
    if not obs.has_hand or not np.isfinite(obs.palm_pose).all() or not np.isfinite(obs.tips).all():
        return None
    return model.inverse(obs.tips, obs.palm_pose, previous)
