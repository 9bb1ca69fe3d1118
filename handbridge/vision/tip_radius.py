"""The fingertip's radius, measured from the user's own contour in both views.

A contour tip's 3D point is the triangulated centre of its tip circle plus the tip's
radius along the finger (`association.TipAssociation.link`). The radius was the hand
model's (the mean of its fingertip radii at the tracked length), which is wrong for a
hand of other proportions and for a thumb (thicker than the other fingers), and wrong
for every finger while the hand's size is not yet measured. Each view's circle fit
already measures the fingertip: its radius [px] at the tip's depth in that camera is
the finger's radius [m]; the two views' measurements are averaged (one camera's
circle can take in a knuckle or a neighbour's outline, so the result is kept within
a band around the model's radius).

In tuning (capsule hands of the real keypoints at other frames than the benchmark's,
and our own renders of other seeds), the contour tips' median error before any fit
fell from 2.16 to 1.85 mm (capsule) and from 1.88 to 1.40 mm (ours); the measured
radius is about 5 % below the drawn one there (the contour's circle fits read small).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handbridge.errors import ConfigError
from handbridge.stereo import StereoRig


@dataclass(frozen=True)
class TipRadiusConfig:
    """How the fingertip radius is measured."""

    measure: bool = True
    """Measure each contour tip's radius from its circle fits (False: the model's mean
    fingertip radius, as before)."""
    band: tuple[float, float] = (0.7, 1.3)
    """(lowest, highest) measured radius as multiples of the model's mean fingertip
    radius; a measurement outside is clipped to the band."""

    def __post_init__(self) -> None:
        lo, hi = self.band
        if not 0.0 < lo <= 1.0 <= hi:
            raise ConfigError(
                f"TipRadiusConfig.band must be (lo, hi) with 0 < lo <= 1 <= hi, got {self.band}"
            )


def measured_radius(
    rig: StereoRig,
    centres: np.ndarray,
    radius_left_px: np.ndarray,
    radius_right_px: np.ndarray,
) -> np.ndarray:
    """(K,) [m] each tip's radius: the mean of its two views' circle radii, each at the
    circle centre's depth in that camera (NaN where a centre is not in front of both).

    Args:
        rig: the stereo rig.
        centres: (K, 3) [m] the triangulated tip-circle centres, left camera frame.
        radius_left_px, radius_right_px: (K,) [px] the circle fits' radii per view.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    z_left = c[:, 2]
    z_right = rig.to_right(c)[:, 2] if len(c) else np.zeros(0)
    left = np.asarray(radius_left_px, dtype=np.float64) * z_left / float(rig.left.fx)
    right = np.asarray(radius_right_px, dtype=np.float64) * z_right / float(rig.right.fx)
    out = 0.5 * (left + right)
    return np.where((z_left > 0) & (z_right > 0), out, np.nan)


def tip_radius(
    rig: StereoRig,
    centres: np.ndarray,
    radius_left_px: np.ndarray,
    radius_right_px: np.ndarray,
    model_radius: float,
    config: TipRadiusConfig | None = None,
) -> np.ndarray:
    """(K,) [m] the radius to add along each finger to its tip-circle centre: the
    measured one (`measured_radius`) clipped to ``config.band`` times ``model_radius``
    [m], ``model_radius`` where it is not measured (or measuring is off)."""
    cfg = config or TipRadiusConfig()
    k = len(np.asarray(centres).reshape(-1, 3))
    if not cfg.measure:
        return np.full(k, float(model_radius))
    r = measured_radius(rig, centres, radius_left_px, radius_right_px)
    lo, hi = cfg.band
    r = np.clip(r, lo * model_radius, hi * model_radius)
    return np.where(np.isfinite(r), r, float(model_radius))
