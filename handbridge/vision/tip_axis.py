"""The finger direction along which a contour tip's radius is added.

A contour tip's 3D point is its triangulated tip-circle centre plus the tip radius along
the finger (`association.TipAssociation.link`). That direction was the centre minus an
"axis point" triangulated from a point taken 3 radii back along each view's 2D tip
direction; those two image points are the images of one 3D point only when the finger
lies parallel to the image planes, so a finger pointing toward or away from the cameras
and across the baseline got a direction tens of degrees off. Now each view's axis line
(through its circle centre, along its 2D axis `TipCandidates.axis`) is back-projected to
a plane holding the finger's axis and the two planes are crossed (`stereo.axis_planes`);
where they meet at a small angle (a finger near an epipolar plane) the old estimate
stays.

Both views' 2D axes must be good: the planes meet at only 10-20 degrees at arm's length
(the baseline over the depth), so each degree of 2D error turns the 3D direction by
several, toward or away from the cameras. The old 2D direction (from the curvature
maximum, which can sit anywhere on the round cap) was 4.5 degrees off on capsule hands
and 2.1 on our renders (median, tuning); `TipCandidates.axis` is 1.5 and 0.9.

Tuning (capsule hands s300/s160/s450 of `bench_capsule_fit`, our renders seeds 7301-7310;
the fused tracker as `bench_vs_mediapipe` runs it): the contour-seen median 1.86 / 1.91 /
2.21 -> 1.39 / 1.17 / 1.12 mm on the capsule hands; on our renders within +-0.1 mm
except pinch (1.15 -> 0.92, 1.18 -> 1.05) and one waving (1.32 -> 1.45). With the
contour tracker alone (no fit) every case tried got better (e.g. waving 1.29 -> 0.99,
capsule s450 2.60 -> 1.11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handbridge.errors import ConfigError
from handbridge.stereo import StereoRig
from handbridge.stereo.axis_planes import axis_directions


@dataclass(frozen=True)
class TipAxisConfig:
    """How a contour tip's finger direction is found."""

    planes: bool = True
    """Cross the two views' back-projected axis planes (False: the direction to the
    centre from the axis point triangulated 3 radii back, as before)."""
    min_plane_angle: float = 0.05
    """[rad] the least angle between the two planes for their crossing to be used; below
    it (a finger near an epipolar plane) the triangulated axis point's direction stays
    (tuning: 3 of ~1200 contour tips met at under 5 degrees, most at 8-20)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_plane_angle < 0.5 * np.pi:
            raise ConfigError(
                "TipAxisConfig.min_plane_angle must be in [0, pi/2) rad, got "
                f"{self.min_plane_angle}"
            )


def tip_directions(
    rig: StereoRig,
    centre_left: np.ndarray,
    direction_left: np.ndarray,
    centre_right: np.ndarray,
    direction_right: np.ndarray,
    triangulated: np.ndarray,
    config: TipAxisConfig | None = None,
) -> np.ndarray:
    """(K, 3) unit finger directions (left camera frame) of tips whose circles are
    centred at ``centre_left`` / ``centre_right`` (K, 2) [px] with 2D directions
    ``direction_left`` / ``direction_right`` (K, 2); ``triangulated`` (K, 3) is the
    direction from the triangulated axis points, kept where the planes cannot say."""
    cfg = config or TipAxisConfig()
    if not cfg.planes:
        return triangulated
    return axis_directions(
        rig, centre_left, direction_left, centre_right, direction_right, triangulated,
        cfg.min_plane_angle,
    ).direction  # fmt: skip


__all__ = ["TipAxisConfig", "tip_directions"]
