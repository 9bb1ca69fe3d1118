"""How human hand keypoints are scaled and placed into the robot's palm frame.

`HandScaling` is the ``scaling`` section of a retarget config: a hand-size scale, a
rotation and translation into the palm frame, and per-finger length factors and shifts.
Units: metres.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RetargetConfigError, choices
from handbridge.hand.joints import BASE_INDICES, FINGERS, TIP_INDICES
from handbridge.retarget.settings import check_floats, check_positive


def _per_finger(values: Any, field: str) -> list[tuple[str, Any]]:
    """(finger, value) pairs of a per-finger field (a mapping or pairs); an unknown finger
    raises `RetargetConfigError` naming ``scaling.<field>`` and the valid fingers."""
    items = list(values.items()) if isinstance(values, Mapping) else list(values)
    for finger, _ in items:
        if finger not in FINGERS:
            raise RetargetConfigError(
                f"scaling.{field}: finger {finger!r} is invalid; valid: {choices(FINGERS)}"
            )
    return items


@dataclass(frozen=True)
class HandScaling:
    """Human hand frame -> robot palm frame: ``p_palm = rotation @ (scale * p_hand) +
    translation``.

    Attributes:
        scale: Hand-size ratio robot / human (unitless, > 0).
        rotation: (3, 3) orthonormal matrix, columns = human hand axes in the palm frame.
            A left hand's frame is the mirror of a right hand's (x -> -x), so a left robot
            whose palm frame is not mirrored needs a reflection (det -1) here.
        translation: (3,) [m] the human wrist (hand-frame origin) in the palm frame.
        finger_scales: Per-finger length factors about each finger's base keypoint
            (finger -> factor, unitless; 1 where not given).
        finger_offsets: Per-finger shifts (finger -> (3,) [m], palm frame) added to that
            finger's targets: a thumb mounted across the palm (the DEX-EE's) takes its
            targets about its own base.
    """

    scale: float = 1.0
    rotation: tuple[tuple[float, float, float], ...] = ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    finger_scales: tuple[tuple[str, float], ...] = ()
    finger_offsets: tuple[tuple[str, tuple[float, float, float]], ...] = ()

    def __post_init__(self) -> None:
        check_positive(self.scale, "scaling.scale")
        offsets = _per_finger(self.finger_offsets, "finger_offsets")
        object.__setattr__(
            self,
            "finger_offsets",
            tuple((str(f), check_floats(v, 3, f"scaling.finger_offsets.{f}")) for f, v in offsets),
        )
        items = _per_finger(self.finger_scales, "finger_scales")
        for finger, factor in items:
            check_positive(factor, f"scaling.finger_scales.{finger}")
        object.__setattr__(self, "finger_scales", tuple((str(f), float(v)) for f, v in items))
        rot = np.asarray(self.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise RetargetConfigError(f"scaling.rotation must be 3x3, got {self.rotation!r}")
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise RetargetConfigError(
                f"scaling.rotation is not orthonormal (R R^T != I): {rot.tolist()}"
            )
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in r) for r in rot))
        object.__setattr__(
            self, "translation", check_floats(self.translation, 3, "scaling.translation")
        )

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) rotation hand -> palm."""
        return np.array(self.rotation)

    def apply(self, points: ArrayLike) -> np.ndarray:
        """(..., 3) [m] hand-frame points -> (..., 3) [m] palm-frame points."""
        p = np.asarray(points, dtype=float)
        return (self.scale * p) @ self.matrix.T + np.array(self.translation)

    def invert(self, points: ArrayLike) -> np.ndarray:
        """(..., 3) [m] palm-frame points -> (..., 3) [m] hand-frame points."""
        p = np.asarray(points, dtype=float) - np.array(self.translation)
        return (p @ self.matrix) / self.scale

    def finger_factors(self, fingers: Sequence[str]) -> np.ndarray:
        """(k,) per-finger length factors (1 where not given), in ``fingers`` order."""
        table = dict(self.finger_scales)
        return np.array([table.get(f, 1.0) for f in fingers])

    def finger_shifts(self, fingers: Sequence[str]) -> np.ndarray:
        """(k, 3) [m] per-finger target offsets (0 where not given), in ``fingers`` order."""
        table = dict(self.finger_offsets)
        return np.array([table.get(f, (0.0, 0.0, 0.0)) for f in fingers], dtype=float)

    def fingertip_targets(self, keypoints: ArrayLike, fingers: Sequence[str]) -> np.ndarray:
        """(..., k, 3) [m] palm-frame fingertip targets from (..., 21, 3) [m] hand-frame
        keypoints: each tip is first moved along its finger, about the finger's base
        keypoint (thumb CMC, finger MCP), by ``finger_scales`` (robot finger length over
        scaled human finger length), then mapped by `apply`."""
        kp = np.asarray(keypoints, dtype=float)
        idx = [FINGERS.index(f) for f in fingers]
        tips = kp[..., [TIP_INDICES[i] for i in idx], :]
        bases = kp[..., [BASE_INDICES[i] for i in idx], :]
        factors = self.finger_factors(fingers)[:, None]
        return self.apply(bases + factors * (tips - bases)) + self.finger_shifts(fingers)

    def fingertips_to_hand(
        self, targets: ArrayLike, bases: ArrayLike, fingers: Sequence[str]
    ) -> np.ndarray:
        """Inverse of `fingertip_targets` for the tips: (k, 3) palm-frame targets and the
        (k, 3) hand-frame base keypoints -> (k, 3) hand-frame tip keypoints."""
        b = np.asarray(bases, dtype=float)
        factors = self.finger_factors(fingers)[:, None]
        shifted = np.asarray(targets, dtype=float) - self.finger_shifts(fingers)
        return b + (self.invert(shifted) - b) / factors


__all__ = [
    "HandScaling",
]
