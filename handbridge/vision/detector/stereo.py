"""Stereo fusion of per-view detections: pair the left and right hands, triangulate
their 21 keypoints, and say how far each 3D keypoint can be trusted.

A left and a right detection are the same hand when their keypoints lie on each other's
epipolar lines (median distance over the confident keypoints), their sides agree (when
both views are sure of it), and the triangulated hand is hand-sized and in front of the
rig. Among several such pairs (two hands in view) the one nearest the tracked hand is
kept, else the most confident. A hand seen in one view only gives no 3D detection: the
result says so (`StereoPairing.reason`), it is not an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError
from handbridge.hand.joints import Side
from handbridge.stereo import StereoRig
from handbridge.vision.detector.base import Detection

PairReason = Literal["paired", "no_hand", "one_view", "no_match"]
PAIR_REASONS: Final[tuple[str, ...]] = ("paired", "no_hand", "one_view", "no_match")
"""Why a pairing gave (or did not give) a 3D detection."""

WRIST, MIDDLE_MCP = 0, 9


@dataclass(frozen=True)
class StereoDetectionConfig:
    """How detections of the two views are paired and triangulated."""

    max_epipolar: float = 12.0
    """[px] largest median epipolar distance of a pair's keypoints."""
    side_sure: float = 0.8
    """A view's side score above this makes its side count: two views sure of different sides are
    not one hand."""
    pixel_sigma: float = 4.0
    """[px] the detector's 2D keypoint noise (one view), for the 3D sigma."""
    min_confidence: float = 0.3
    """Keypoints below this confidence in either view are not valid."""
    palm_range: tuple[float, float] = (0.05, 0.14)
    """[m] plausible wrist-to-middle-MCP distance of a triangulated hand."""
    depth_range: tuple[float, float] = (0.15, 3.0)
    """[m] plausible wrist depth."""

    def __post_init__(self) -> None:
        if not self.max_epipolar > 0:
            raise ConfigError(f"max_epipolar must be > 0 px, got {self.max_epipolar!r}")
        if not self.pixel_sigma > 0:
            raise ConfigError(f"pixel_sigma must be > 0 px, got {self.pixel_sigma!r}")
        if not 0.0 <= self.side_sure <= 1.0 or not 0.0 <= self.min_confidence <= 1.0:
            raise ConfigError("side_sure and min_confidence must be in [0, 1]")


@dataclass(frozen=True, eq=False)
class StereoDetection:
    """One hand detected in both views and triangulated.

    Attributes:
        keypoints: (21, 3) [m] in the left camera frame, MediaPipe order.
        sigma: (21,) [m] standard deviation of each 3D keypoint (isotropic bound).
        valid: (21,) bool: confident in both views and triangulated in front.
        side: the side both views agree on (or the surer view's).
        score: in [0, 1], the lower of the two views' scores.
        epipolar: [px] median epipolar distance of the pair's keypoints.
        left: the left view's detection.
        right: the right view's detection.
    """

    keypoints: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray
    side: Side
    score: float
    epipolar: float
    left: Detection
    right: Detection

    @property
    def wrist(self) -> np.ndarray:
        """(3,) [m] the wrist keypoint."""
        return np.asarray(self.keypoints[WRIST]).copy()


class StereoPairing(NamedTuple):
    """Result of pairing one stereo frame's detections.

    Attributes:
        detection: the paired hand, or None.
        reason: one of `PAIR_REASONS` (``paired`` when there is a detection).
        candidates: number of consistent pairs found (2+ when two hands were in view).
    """

    detection: StereoDetection | None
    reason: PairReason
    candidates: int


def keypoint_sigma(
    rig: StereoRig, keypoints: np.ndarray, epipolar: np.ndarray, pixel_sigma: float
) -> np.ndarray:
    """(N,) [m] first-order 3D noise of triangulated points.

    Depth noise ``Z^2 / (f B) * sqrt(2) * s`` and lateral noise ``Z / f * s`` with the
    2D noise ``s`` [px] raised by the point's own epipolar residual (a point off its
    epipolar line was measured worse than the rest).
    """
    z = np.abs(keypoints[:, 2])
    s = np.sqrt(pixel_sigma**2 + 0.5 * np.square(epipolar))
    depth = rig.depth_std(z, sigma_disparity=1.0) * np.sqrt(2.0) * s
    f = 0.5 * (rig.left.fx + rig.right.fx)
    lateral = z / f * s
    return np.asarray(np.sqrt(np.square(depth) + 2.0 * np.square(lateral)))


def triangulate_pair(
    rig: StereoRig, left: Detection, right: Detection, config: StereoDetectionConfig
) -> StereoDetection | None:
    """The two views' detections as one 3D hand, or None when they are not one hand."""
    cfg = config
    if (
        left.side != right.side
        and left.side_score > cfg.side_sure
        and right.side_score > cfg.side_sure
    ):
        return None
    conf = np.minimum(left.confidence, right.confidence)
    usable = conf >= cfg.min_confidence
    if usable.sum() < 6:
        return None
    epi = rig.epipolar_distance(left.keypoints, right.keypoints, symmetric=True)
    med = float(np.median(epi[usable]))
    if med > cfg.max_epipolar:
        return None
    pts = rig.triangulate(left.keypoints, right.keypoints)
    ok = usable & np.isfinite(pts).all(axis=1) & (pts[:, 2] > 0)
    if not (ok[WRIST] and ok[MIDDLE_MCP]):
        return None
    palm = float(np.linalg.norm(pts[MIDDLE_MCP] - pts[WRIST]))
    z = float(pts[WRIST, 2])
    if not (cfg.palm_range[0] <= palm <= cfg.palm_range[1]):
        return None
    if not (cfg.depth_range[0] <= z <= cfg.depth_range[1]):
        return None
    sigma = keypoint_sigma(rig, np.nan_to_num(pts), epi, cfg.pixel_sigma)
    sigma = np.where(ok, sigma, np.inf)
    side = left.side if left.side_score >= right.side_score else right.side
    pts = np.where(ok[:, None], pts, np.nan)
    for a in (pts, sigma, ok):
        a.setflags(write=False)
    return StereoDetection(
        keypoints=pts,
        sigma=sigma,
        valid=ok,
        side=side,
        score=min(left.score, right.score),
        epipolar=med,
        left=left,
        right=right,
    )


def pair_detections(
    rig: StereoRig,
    left: Sequence[Detection],
    right: Sequence[Detection],
    near: ArrayLike | None = None,
    side: Side | None = None,
    config: StereoDetectionConfig | None = None,
) -> StereoPairing:
    """The hand seen in both views, triangulated.

    Args:
        rig: the calibrated stereo rig.
        left: detections in the left image.
        right: detections in the right image.
        near: (3,) [m] the tracked hand's wrist in the left camera frame: with several
            consistent pairs the nearest is kept.
        side: the tracked hand's side: pairs of the other side (both views sure) are
            dropped when one of this side exists.
        config: pairing thresholds.
    """
    cfg = config or StereoDetectionConfig()
    if not left and not right:
        return StereoPairing(None, "no_hand", 0)
    if not left or not right:
        return StereoPairing(None, "one_view", 0)
    cands = [
        d for ld in left for rd in right if (d := triangulate_pair(rig, ld, rd, cfg)) is not None
    ]
    if not cands:
        return StereoPairing(None, "no_match", 0)
    if side is not None and any(c.side == side for c in cands):
        cands = [c for c in cands if c.side == side]
    if near is not None and np.isfinite(np.asarray(near, np.float64)).all():
        p = np.asarray(near, np.float64).reshape(3)
        best = min(cands, key=lambda c: float(np.linalg.norm(c.wrist - p)))
    else:
        best = max(cands, key=lambda c: c.score - 0.01 * c.epipolar)
    return StereoPairing(best, "paired", len(cands))
