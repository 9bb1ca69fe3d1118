"""Where the detector puts a fingertip: short of the finger's most distal point.

The tracker's tips (the contour's, the fit's, the ground truth of the benchmarks) are
each finger's most distal point. MediaPipe's tip landmark sits back from it, on the
finger pad: in both views, 5 px along the finger at 0.5 m (its perpendicular error is
0.5 px), so the triangulated tip lies 5-10 mm short along the finger, by an amount that
depends on the finger (measured on our own renders, seeds 7501-7512, hands of 0.15-0.22
m, detection against truth, median over renders [mm]: thumb 9.5, index 4.8, middle 8.1,
ring 8.0, little 5.2; a hand model that is not ours gives much the same).

`TipOffset` learns each finger's offset for this user online: on a frame where the
contour measures a tip and the detector ran, the contour tip's distance along the
detected finger (the detected tip minus its DIP, in 3D) is one sample; a contour tip
farther than ``max_across`` from the detected finger's line is another finger or a
misnamed tip and is no sample. The offset is the median of the last ``window`` samples
together with the prior counted ``prior_weight`` times, within ``bounds``. `shifted`
moves a detection's tips that far along their fingers, in 3D and in each view (the 3D
move projected), so that what is triangulated, checked against the epipolar lines or
placed on a view's ray (`fill_value`) stays one consistent detection.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from handbridge.errors import ConfigError, check_at_least
from handbridge.hand import TIP_INDICES
from handbridge.stereo import StereoRig
from handbridge.vision.detector.stereo import StereoDetection

_TIPS = np.array(TIP_INDICES)


@dataclass(frozen=True)
class TipOffsetConfig:
    """How far the detector's tips are moved along their fingers."""

    prior: tuple[float, float, float, float, float] = (0.0095, 0.005, 0.008, 0.008, 0.005)
    """[m] per finger (thumb first) the offset before any sample: MediaPipe's tip landmark
    against the most distal point on our own renders (module docstring), 0.5 mm steps;
    all 0: no offset until samples come."""
    prior_weight: int = 5
    """The prior counts as this many samples in each finger's median; >= 0 (0: the samples
    alone once there is one)."""
    window: int = 40
    """Samples kept per finger (the most recent); >= 1."""
    max_across: float = 0.008
    """[m] a contour tip farther than this from the detected finger's line (through its DIP
    and tip) is not a sample."""
    bounds: tuple[float, float] = (-0.005, 0.02)
    """[m] (low, high) a sample outside is dropped, and the offset is kept within."""

    def __post_init__(self) -> None:
        if len(self.prior) != 5 or not all(np.isfinite(self.prior)):
            raise ConfigError(
                f"TipOffsetConfig.prior must be 5 finite offsets [m], got {self.prior!r}"
            )
        check_at_least(self.prior_weight, 0, "TipOffsetConfig.prior_weight")
        check_at_least(self.window, 1, "TipOffsetConfig.window")
        check_at_least(self.max_across, 0, "TipOffsetConfig.max_across", "m")
        low, high = self.bounds
        if not (np.isfinite(low) and np.isfinite(high) and low <= high):
            raise ConfigError(
                f"TipOffsetConfig.bounds must be finite (low, high) [m] with low <= high, "
                f"got {self.bounds!r}"
            )


def finger_axes(det: StereoDetection) -> np.ndarray:
    """(5, 3) unit directions of the detected distal segments (DIP to tip), NaN where a
    keypoint is missing or the segment has no length."""
    kp = np.asarray(det.keypoints, dtype=np.float64)
    seg = kp[_TIPS] - kp[_TIPS - 1]
    n = np.linalg.norm(seg, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-6, seg / n, np.nan)


class TipOffset:
    """Each finger's offset from the detector's tip to the most distal point, learned online.

    Args:
        config: prior, window and gates.
    """

    def __init__(self, config: TipOffsetConfig | None = None) -> None:
        self.config = config or TipOffsetConfig()
        self._samples: list[deque[float]] = [deque(maxlen=self.config.window) for _ in range(5)]

    def learn(self, det: StereoDetection, tips: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Take the ``measured`` (5,) bool tips (the contour's, (5, 3) [m] ``tips``) as
        samples against this frame's detection; returns (5,) bool which were taken."""
        axes = finger_axes(det)
        kp = np.asarray(det.keypoints, dtype=np.float64)[_TIPS]
        gap = np.asarray(tips, dtype=np.float64) - kp
        along = np.einsum("ij,ij->i", gap, axes)
        across = np.linalg.norm(gap - along[:, None] * axes, axis=1)
        low, high = self.config.bounds
        with np.errstate(invalid="ignore"):
            take = (
                np.asarray(measured, dtype=bool)
                & np.asarray(det.valid, dtype=bool)[_TIPS]
                & np.isfinite(along)
                & (across <= self.config.max_across)
                & (along >= low)
                & (along <= high)
            )
        for f in np.flatnonzero(take):
            self._samples[f].append(float(along[f]))
        return np.asarray(take)

    def offsets(self) -> np.ndarray:
        """(5,) [m] each finger's offset: the median of its samples and the prior
        (``prior_weight`` times), within ``bounds``."""
        cfg = self.config
        out = np.empty(5)
        for f in range(5):
            values = [*self._samples[f], *([cfg.prior[f]] * cfg.prior_weight)]
            out[f] = np.median(values) if values else cfg.prior[f]
        return np.clip(out, *cfg.bounds)

    def samples(self) -> list[int]:
        """How many samples each finger holds."""
        return [len(s) for s in self._samples]

    def shifted(self, rig: StereoRig, det: StereoDetection) -> StereoDetection:
        """``det`` with each valid tip moved its finger's offset along its detected
        distal segment (3D), and each view's 2D tip by the projection of that move."""
        move = self.offsets()[:, None] * finger_axes(det)  # (5, 3) [m]
        kp = np.array(det.keypoints, dtype=np.float64)
        ok = np.asarray(det.valid, dtype=bool)[_TIPS] & np.isfinite(move).all(axis=1)
        if not ok.any():
            return det
        tips = _TIPS[ok]
        before = rig.project(kp[tips])
        kp[tips] += move[ok]
        after = rig.project(kp[tips])
        views = []
        for v, view in enumerate((det.left, det.right)):
            uv = np.array(view.keypoints, dtype=np.float64)
            step = after[v] - before[v]
            good = np.isfinite(step).all(axis=1)
            uv[tips[good]] += step[good]
            views.append(dataclasses.replace(view, keypoints=uv))
        kp.setflags(write=False)
        return dataclasses.replace(det, keypoints=kp, left=views[0], right=views[1])
