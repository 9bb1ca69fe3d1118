"""Fusion of the keypoint detector with the contour tracker and the silhouette model fit.

Once per frame the tracker calls `DetectorFusion.step`: the detector runs when it pays
(`wants`: on a cold start or after a loss, when the last frame measured fewer than
``min_seen`` tips, and on every ``every``-th frame); each view is searched around its
last detection, else around the tracked hand's projection (a crop: the palm detector is
skipped), else whole; the views' hands are paired and triangulated (`pair_detections`).
The detection (`DetectedHand`) is used three ways:

- seed: on a cold start the fit starts from the detection's pose (`start_pose`, the
  hand model's IK of the 21 keypoints) instead of the blind cold search;
- anchors: tips the contour does not measure are anchored (softly, as the fit's other
  measured tips) to the detected tips within ``anchor_gate`` of the prediction
  (`DetectedHand.anchors`); where the contour measures a tip, the contour and the fit
  decide;
- fill: a tip that neither the contour nor the fit's silhouette supports takes the
  detected value, moved onto its own finger's triangulated outline when one lies within
  ``refine_radius``, or the accepted fit's value when that agrees (``fill_gate``), with
  source ``"detector"`` and confidence `DETECTOR_CONFIDENCE` (`resolve`).

Every tip leaves with a source from `TIP_SOURCES` (`handbridge.vision.observation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, NamedTuple

import numpy as np

from handbridge.errors import ConfigError, HandbridgeError
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.stereo import StereoRig
from handbridge.vision.detector.base import (
    CheckedDetector,
    Detection,
    KeypointDetector,
    detection_from_keypoints,
)
from handbridge.vision.detector.stereo import (
    StereoDetection,
    StereoDetectionConfig,
    StereoPairing,
    pair_detections,
)
from handbridge.vision.observation import Side

TIPS: Final = np.array(TIP_INDICES)
DETECTOR_CONFIDENCE: Final = 0.4
"""Confidence of a tip whose value comes from the detector (the contour's is 1, the
fit's 0.5, a prediction's 0.2)."""


@dataclass(frozen=True)
class FusionConfig:
    """When the detector runs and how much its keypoints count.

    Attributes:
        every: run the detector on every n-th frame even when the tracker is confident
            (it also runs on cold starts and when tips are unmeasured); >= 1.
        min_seen: fewer tips measured (contour or fit) than this in the last frame: run.
        anchor_gate: [m] a detected tip farther than this from the fit's prediction is
            not used as an anchor (the detector's occasional wrong finger).
        fill_gate: [m] a detected tip farther than this from an accepted fit's tip is
            not reported (the fit's silhouette contradicts it); the fit's predicted
            value is kept, flagged predicted.
        crop: search around the tracked hand's projection when there is no recent
            detection in a view (the palm detector is skipped).
        refine_radius: [m] a filled tip moves to the most distal triangulated contour
            point along its finger within this distance of the detected tip (the
            silhouette's outline is more precise than the detector); 0: off.
        stereo: how the views' detections are paired.
    """

    every: int = 5
    min_seen: int = 5
    anchor_gate: float = 0.03
    fill_gate: float = 0.03
    crop: bool = True
    refine_radius: float = 0.012
    stereo: StereoDetectionConfig = field(default_factory=StereoDetectionConfig)

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ConfigError(f"FusionConfig.every must be >= 1, got {self.every}")
        if not 0 <= self.min_seen <= 5:
            raise ConfigError(f"FusionConfig.min_seen must be in 0..5, got {self.min_seen}")
        if not (self.anchor_gate > 0 and self.fill_gate > 0):
            raise ConfigError(
                f"FusionConfig.anchor_gate and fill_gate must be > 0 m, got "
                f"{self.anchor_gate}, {self.fill_gate}"
            )


class DetectedHand(NamedTuple):
    """What the model fit takes from this frame's detection.

    Attributes:
        detection: the triangulated detection.
        seed: its pose for the hand model (a cold start's seed), or None.
        gate: [m] `FusionConfig.anchor_gate`.
    """

    detection: StereoDetection
    seed: HandPose | None
    gate: float

    def anchors(
        self, tips: np.ndarray, measured: np.ndarray, expect: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Tip anchors for the fit: the measured ones, plus detected tips where the
        contour measured none (within ``gate`` of ``expect``, the prediction).

        Args:
            tips: (5, 3) [m] the tracker's tips.
            measured: (5,) bool those measured (the fit's anchors so far).
            expect: (5, 3) [m] the fit's predicted tips, or None on a cold start.

        Returns:
            ``(tips (5, 3) [m], anchored (5,) bool)``.
        """
        d = self.detection.keypoints[TIPS]
        ok = self.detection.valid[TIPS] & ~measured
        if expect is not None:
            ok &= np.linalg.norm(np.nan_to_num(d - expect, nan=np.inf), axis=1) <= self.gate
        return np.where(ok[:, None], d, tips), measured | ok


class Resolved(NamedTuple):
    """Tips after fusion (``tips_seen`` is unchanged: it stays the silhouette's word).

    Attributes:
        tips: (5, 3) [m] values, left camera frame.
        confidence: (5,) in [0, 1].
        source: per tip, one of `TIP_SOURCES`.
    """

    tips: np.ndarray
    confidence: np.ndarray
    source: tuple[str, ...]


class DetectorFusion:
    """The detector's side of the tracker: schedule, crops, pairing, seeds, anchors.

    Args:
        rig: the stereo rig.
        detector: any `KeypointDetector` (wrapped in `CheckedDetector` if it is not).
        model: the tracker's hand model (for the seed pose).
        config: schedule and gates.
    """

    def __init__(
        self,
        rig: StereoRig,
        detector: KeypointDetector,
        model: HandModel,
        config: FusionConfig | None = None,
    ) -> None:
        self.rig = rig
        self.detector = (
            detector if isinstance(detector, CheckedDetector) else CheckedDetector(detector)
        )
        self.model = model
        self.config = config or FusionConfig()
        self._last: list[Detection | None] = [None, None]
        self._last_frame = -(2**31)
        self._frame = 0
        self._seen_last = 0
        self.runs = 0
        self.last: StereoPairing | None = None

    def reset(self) -> None:
        """Forget the crops and the schedule."""
        self._last = [None, None]
        self._last_frame = -(2**31)
        self._seen_last = 0
        self.last = None

    def wants(self, frame: int, cold: bool) -> bool:
        """Whether the detector should run on frame number ``frame``."""
        self._frame = frame
        return cold or self._seen_last < self.config.min_seen or frame % self.config.every == 0

    def note_seen(self, seen: int) -> None:
        """Tell the schedule how many tips this frame measured without the detector."""
        self._seen_last = int(seen)

    def detect(
        self,
        left: np.ndarray,
        right: np.ndarray,
        side: Side,
        tracked: np.ndarray | None = None,
    ) -> StereoPairing:
        """The hand in both views this frame, triangulated.

        Args:
            left, right: the frame's (H, W, 3) uint8 BGR images.
            side: the tracked hand's side.
            tracked: (21, 3) [m] the tracked hand's keypoints (a prediction of the fit),
                for the crop and to choose among several hands; None when lost.
        """
        self.runs += 1
        recent = self._frame - self._last_frame <= 1
        hints: list[Detection | None] = [None, None]
        near = None
        if tracked is not None and np.isfinite(tracked).all():
            near = tracked[0]
            if self.config.crop:
                uv = self.rig.project(tracked)
                hints = [
                    detection_from_keypoints(p, side) if np.isfinite(p).all() else None for p in uv
                ]
        if recent:
            hints = [h if last is None else last for h, last in zip(hints, self._last, strict=True)]
        views = [
            self.detector.detect(img, hint) for img, hint in zip((left, right), hints, strict=True)
        ]
        if near is None and self.last is not None and self.last.detection is not None and recent:
            near = self.last.detection.wrist
        res = pair_detections(
            self.rig, views[0], views[1], near=near, side=side, config=self.config.stereo
        )
        if res.detection is not None:
            self._last = [res.detection.left, res.detection.right]
        else:
            self._last = [v[0] if v else None for v in views]
        self._last_frame = self._frame
        self.last = res
        return res

    def start_pose(self, det: StereoDetection, side: Side) -> HandPose | None:
        """The hand model's pose for a detection (its IK), a seed for the fit; None
        when keypoints are missing or the IK fails."""
        if not det.valid.all() or (det.side != side and det.left.side_score > 0.9):
            return None
        try:
            return self.model.inverse_keypoints(det.keypoints)
        except HandbridgeError:
            return None

    def step(
        self,
        left: np.ndarray,
        right: np.ndarray,
        side: Side,
        frame: int,
        cold: bool,
        tracked: np.ndarray | None,
    ) -> DetectedHand | None:
        """This frame's detection for the fit, when the schedule asks for one.

        Args:
            left, right: the frame's images.
            side: the tracked hand's side.
            frame: the tracker's frame counter.
            cold: the fit has no warm start (a cold start or after a loss).
            tracked: (21, 3) [m] the fit's predicted keypoints, or None.
        """
        if not self.wants(frame, cold):
            return None
        det = self.detect(left, right, side, tracked).detection
        if det is None:
            return None
        seed = self.start_pose(det, side) if cold else None
        return DetectedHand(det, seed, self.config.anchor_gate)

    def resolve(
        self,
        det: StereoDetection | None,
        tips: np.ndarray,
        seen: np.ndarray,
        confidence: np.ndarray,
        source: tuple[str, ...],
        fitted: np.ndarray | None,
        contour3d: np.ndarray | None = None,
    ) -> Resolved:
        """Fill the tips neither the contour nor the fit measured from the detection.

        Args:
            det: this frame's detection, or None.
            tips, seen, confidence, source: the tracker's tips so far.
            fitted: (5, 3) [m] the tips of this frame's accepted fit (anchored to the
                detection), or None without one.
            contour3d: (M, 3) [m] the triangulated contour, for `refine_radius`.
        """
        self.note_seen(int(seen.sum()))
        if det is None:
            return Resolved(tips, confidence, source)
        d = det.keypoints[TIPS]
        fill = det.valid[TIPS] & ~seen
        value = d
        if fitted is not None:
            close = np.linalg.norm(fitted - d, axis=1) <= self.config.fill_gate
            fill &= close
            value = fitted
        value = np.array(value, dtype=np.float64)
        r = self.config.refine_radius
        if r > 0 and contour3d is not None and len(contour3d) and fill.any():
            dip = det.keypoints[TIPS - 1]
            finger = d - dip
            finger /= np.maximum(np.linalg.norm(finger, axis=1, keepdims=True), 1e-9)
            for i in np.flatnonzero(fill):
                near = contour3d[np.linalg.norm(contour3d - d[i], axis=1) <= r]
                if len(near):
                    # only points nearer this finger's distal segment than any other's
                    # (a neighbouring finger's outline lies within the radius too)
                    own = np.argmin(_segment_distances(near, dip, d), axis=1) == i
                    if own.any():
                        value[i] = near[own][np.argmax(near[own] @ finger[i])]
        tips = np.where(fill[:, None], value, tips)
        conf = np.where(fill, DETECTOR_CONFIDENCE, confidence)
        src = tuple("detector" if f else s for f, s in zip(fill, source, strict=True))
        return Resolved(tips, conf, src)


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, K) distances [m] of (N, 3) points to the K segments a[k] -> b[k] (NaN: inf)."""
    ab = b - a  # (K, 3)
    ap = points[:, None, :] - a[None]  # (N, K, 3)
    s = np.clip(
        np.einsum("nkj,kj->nk", ap, ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-12), 0, 1
    )
    d = np.linalg.norm(ap - s[..., None] * ab[None], axis=2)
    return np.asarray(np.nan_to_num(d, nan=np.inf))
