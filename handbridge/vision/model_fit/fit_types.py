"""What a silhouette fit takes and gives: `FitData` (the silhouettes and anchor tips of
one fit), `FitResult` (a fitted hand), `ColdStep` (one step of a spread cold search).
Units: metres (left camera frame), pixels (rms)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.hand import HandPose
from handbridge.vision.model_fit.silhouette import Silhouette


class FitResult(NamedTuple):
    """A fitted hand.

    Attributes:
        pose: the fitted `HandPose` (wrist_pose = hand_to_left camera).
        keypoints: (21, 3) [m] fitted keypoints in the left camera frame.
        tips: (5, 3) [m] fitted fingertips (FINGERS order), left camera frame.
        rms_px: rms of the silhouette residuals [px].
        accepted: rms_px within the configured bound and the fit is finite.
        nfev: function evaluations spent (all hypotheses).
    """

    pose: HandPose
    keypoints: np.ndarray
    tips: np.ndarray
    rms_px: float
    accepted: bool
    nfev: int


class ColdStep(NamedTuple):
    """One step of a spread cold search (`SilhouetteFitter.fit_starts`).

    Attributes:
        fit: the best fit of the starts refined, or None.
        refined: (n,) indices of the starts refined in this step (past the screen):
            the ones a caller counts as tried.
        others: the poses of the other starts refined, best first (at a wrong hand
            size the least rms may be a distorted pose; a size search tries these too).
        screened: (m,) indices of the starts screened in this step (``cold_screen``;
            without a screen the starts refined).
        screen_px: [px] the best screened start's rms where the step refined none of
            them (``cold_hopeless_px``), else None.
    """

    fit: FitResult | None
    refined: np.ndarray
    others: tuple[HandPose, ...] = ()
    screened: np.ndarray = np.zeros(0, np.intp)
    screen_px: float | None = None


_Best = tuple[float, np.ndarray, np.ndarray]
"""A fit: (rms_px, parameters (21,), base rotation (3, 3))."""


class FitData(NamedTuple):
    """What one fit is fitted to: the two silhouettes and the measured tips anchoring it."""

    views: tuple[Silhouette, Silhouette]
    """Left and right `Silhouette`."""
    tips: np.ndarray
    """(5, 3) [m] measured tips in the left camera frame (zeros where none)."""
    tips_seen: np.ndarray
    """(5,) bool which of ``tips`` are measured (and finite): only these anchor."""

    @classmethod
    def of(
        cls,
        views: tuple[Silhouette, Silhouette],
        tips: ArrayLike | None = None,
        tips_seen: ArrayLike | None = None,
    ) -> FitData:
        """The fit's data from a caller's optional tips (see `SilhouetteFitter.fit`)."""
        tp = np.zeros((5, 3)) if tips is None else np.asarray(tips, dtype=np.float64)
        ts = np.zeros(5, bool) if tips_seen is None else np.asarray(tips_seen, bool).copy()
        ts &= np.isfinite(tp).all(axis=1)
        return cls(views, tp, ts)


__all__ = ["ColdStep", "FitData", "FitResult"]
