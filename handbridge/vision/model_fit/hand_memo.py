"""`HandMemo`: the capsules of the last fitted hand asked about, and its parts' contour
residuals, kept for the next question.

The verdicts on one fit (`handbridge.vision.tip_verdict`, `SilhouetteFitter.partial`,
the tracker's blind-finger test) ask several questions of the same hand on the same
silhouettes; each used to build and project its capsules again, and the parts'
residuals were evaluated up to three times. The answers are the same bits: a memo of one
hand, keyed on its keypoints' bytes (and the silhouettes' identity). Units: metres,
pixels.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.vision.model_fit import evidence
from handbridge.vision.model_fit.geometry import (
    Cameras,
    Capsules,
    ProjectedCapsules,
    _Geometry,
    capsules_at,
    project_capsules,
)
from handbridge.vision.model_fit.silhouette import Silhouette

Projected = tuple[ProjectedCapsules, ProjectedCapsules]
"""A hand's capsules in the left and right view."""


class HandMemo:
    """The capsules (and parts' residuals) of the last hand asked for.

    Args:
        geometry: the fitted model's capsule geometry.
        cameras: the rig's cameras as the kernels take them.
    """

    def __init__(self, geometry: _Geometry, cameras: Cameras) -> None:
        self.geometry = geometry
        self.cameras = cameras
        self._caps: tuple[bytes, Capsules, Projected] | None = None
        self._parts: tuple[bytes, tuple[Silhouette, ...], np.ndarray, np.ndarray] | None = None

    @staticmethod
    def key(keypoints: ArrayLike) -> bytes:
        """The bytes of ``keypoints`` (21, 3) [m]: which hand an entry holds."""
        return np.asarray(keypoints, dtype=np.float64).reshape(21, 3).tobytes()

    def capsules(self, keypoints: ArrayLike) -> tuple[Capsules, Projected]:
        """The capsules of the hand at ``keypoints`` (21, 3) [m] (left camera frame)
        and their projections (the kernels that take them only read them)."""
        key = self.key(keypoints)
        memo = self._caps
        if memo is None or memo[0] != key:
            caps = capsules_at(self.geometry, keypoints)
            memo = self._caps = (key, caps, project_capsules(caps, self.cameras))
        return memo[1], memo[2]

    def part_residuals(
        self, keypoints: ArrayLike, views: tuple[Silhouette, Silhouette]
    ) -> tuple[np.ndarray, np.ndarray]:
        """`evidence.part_residuals` of the hand at ``keypoints`` (21, 3) [m] on
        ``views``: (6, 2) rms [px] and (6, 2) counts (copies)."""
        key = self.key(keypoints)
        memo = self._parts
        if (
            memo is None
            or memo[0] != key
            or memo[1][0] is not views[0]
            or memo[1][1] is not views[1]
        ):
            rms, count = evidence.part_residuals(self.capsules(keypoints)[1], views)
            memo = self._parts = (key, views, rms, count)
        return memo[2].copy(), memo[3].copy()


__all__ = ["HandMemo"]
