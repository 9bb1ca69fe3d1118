"""`StereoFrame`: one synchronised pair of camera images, the input of perception."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """A left/right image pair as it arrives from a source.

    Attributes:
        left: (H, W, 3) uint8 BGR image of the left camera.
        right: (H, W, 3) uint8 BGR image of the right camera.
        t_left: capture time of the left image [s].
        t_right: capture time of the right image [s].
        index: frame number in its source (0-based).
        truth: ground truth attached by the synthetic renderer only (a
            `handbridge.render.GroundTruth`), ``None`` otherwise. The tracker never
            reads it; it exists so that every stage can be scored.

    Images are not validated here: sources may deliver anything, and the tracker's
    input check turns a bad image into a clear `VisionError`.
    """

    left: np.ndarray
    right: np.ndarray
    t_left: float
    t_right: float
    index: int
    truth: Any | None = None

    @property
    def timestamp(self) -> float:
        """The pair's time [s]: the later of the two capture times."""
        return max(self.t_left, self.t_right)

    @property
    def skew(self) -> float:
        """Time between the two captures [s] (right minus left)."""
        return self.t_right - self.t_left

    def without_truth(self) -> StereoFrame:
        """The same frame with its ground truth removed."""
        return StereoFrame(self.left, self.right, self.t_left, self.t_right, self.index)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the left image."""
        return tuple(np.shape(self.left))
