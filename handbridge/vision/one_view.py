"""Fitted tips reported because they form the hand's outline in one view (`one_view_tips`).

Where a finger points across one view's line of sight its tip forms that view's outline
and the silhouette fit places it there; the other view may show the tip only inside the
silhouette (in front of the palm or a neighbour), and in clutter the occluder test
(non-background colours near the tip count as an object) withholds it. Such a tip is
reported (verdict ``"one_view"``, `handbridge.vision.tip_verdict`) where, in one view,
enough of the hand's own outline lies on its distal capsule and enough contour points
on its finger. Units: counts of contour points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handbridge.errors import ConfigError, VisionError


@dataclass(frozen=True)
class OneViewConfig:
    """When a fitted tip that the occluder test withholds is reported because it forms
    the hand's outline in one view (verdict ``"one_view"``, `TipJudge.judge`).

    Where the finger points across one view's line of sight its tip forms that view's
    outline and the fit places it there; the other view may show it only inside the
    silhouette (in front of the palm or a neighbour) and the occluder test (clutter of
    non-background colours near the tip counts as an object) withholds it. Tuning
    (random, waving and rotating renders, seeds 6201-6228): of the withheld tips, 13 of
    66 within 10 mm and none of 82 worse had both counts (with fewer points on the tip,
    a knuckle or a neighbour's edge near it, they were up to 55 mm off); tracked, the 45
    tips so reported were 1.6 mm off (median), p90 6.7 mm, one 25 mm."""

    enabled: bool = True
    """Report such tips at all (False: the occluder test's verdict stands)."""
    tip_points: int = 10
    """Outline points (the hand's own edge, within ``fit.support_px``) on the tip's distal
    capsule in that view (`SilhouetteFitter.tip_outline_counts`; tuning: 8-13 kept as
    many tips, none wrong with ``finger_points`` 5) (>= 1)."""
    finger_points: int = 5
    """And contour points nearest to the finger's capsules in that view
    (`SilhouetteFitter.part_residuals`; 4-6 gave the same counts at 9-11) (>= 1)."""

    def __post_init__(self) -> None:
        for name in ("tip_points", "finger_points"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"OneViewConfig.{name} must be an int >= 1, got {value!r}")


def one_view_tips(
    tip_points: np.ndarray, finger_points: np.ndarray, config: OneViewConfig
) -> np.ndarray:
    """(5,) bool: the fingers (FINGERS order) that show their tip on the outline in at
    least one view: ``tip_points`` (2, 5) outline points on each finger's distal capsule
    per view (`SilhouetteFitter.tip_outline_counts`) at least ``config.tip_points``,
    and ``finger_points`` (2, 5) contour points nearest to its capsules in that same
    view at least ``config.finger_points``; none unless ``config.enabled``."""
    tip = np.asarray(tip_points)
    finger = np.asarray(finger_points)
    if tip.shape != (2, 5) or finger.shape != (2, 5):
        raise VisionError(f"one_view_tips takes (2, 5) counts, got {tip.shape} and {finger.shape}")
    if not config.enabled:
        return np.zeros(5, bool)
    shown = (tip >= config.tip_points) & (finger >= config.finger_points)
    return np.asarray(shown.any(axis=0))


__all__ = ["OneViewConfig", "one_view_tips"]
