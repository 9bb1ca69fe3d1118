"""Hand hypotheses over time and between cameras (thesis 4.2, 4.4, 5.2).

A new hand is associated between the two cameras once, by the distance of one blob's
centroid to the epipolar line of the other's (plus a size check); afterwards each view's
blob is followed over time with a constant-velocity predictor of its centroid and an
optimal assignment (Hungarian, scipy's ``linear_sum_assignment``) of blobs to predicted
tracks. Track ids are stable while the hand stays in view.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from handbridge.errors import ConfigError
from handbridge.vision.blobs import Blob, pair_measures


@dataclass(frozen=True)
class TrackingConfig:
    """Settings of the blob tracker."""

    max_epipolar: float = 25.0
    """Largest centroid-to-epipolar-line distance of a new stereo pair [px]."""
    max_area_ratio: float = 2.5
    """Largest area ratio of the two blobs of a new stereo pair."""
    gate: float = 0.8
    """Largest distance of a blob from its predicted centroid, as a multiple of the blob's
    semi-major axis."""
    max_missed: int = 2
    """Frames a track survives without a blob in one of the views."""

    def __post_init__(self) -> None:
        if self.max_epipolar <= 0 or self.max_area_ratio < 1 or self.gate <= 0:
            raise ConfigError("tracking max_epipolar > 0, max_area_ratio >= 1, gate > 0 needed")
        if self.max_missed < 0:
            raise ConfigError(f"tracking max_missed must be >= 0, got {self.max_missed}")


def stereo_pairs(
    left: list[Blob], right: list[Blob], fundamental: ArrayLike, config: TrackingConfig
) -> list[tuple[int, int, float]]:
    """Optimal one-to-one stereo association of blobs: (i_left, j_right, cost [px]).

    The cost is the symmetric centroid-to-epipolar-line distance; pairs beyond the
    epipolar or area-ratio limits are not made. Sorted by cost.
    """
    if not left or not right:
        return []
    pairs = pair_measures(left, right, fundamental)
    d, ratio = pairs.epipolar, pairs.area_ratio
    bad = (d > config.max_epipolar) | (ratio > config.max_area_ratio)
    cost = np.where(bad, 1e9, d + 5.0 * (ratio - 1.0))
    rows, cols = linear_sum_assignment(cost)
    out = [
        (int(i), int(j), float(d[i, j])) for i, j in zip(rows, cols, strict=True) if not bad[i, j]
    ]
    return sorted(out, key=lambda p: p[2])


@dataclass
class ViewTrack:
    """Constant-velocity state of one hand's blob in one view [px], [px/s]."""

    centroid: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    axis: float = 50.0
    time: float = 0.0
    missed: int = 0

    def predict(self, t: float) -> np.ndarray:
        """Predicted centroid at time ``t`` [s]."""
        return self.centroid + self.velocity * max(t - self.time, 0.0)

    def update(self, blob: Blob, t: float) -> None:
        """Take the blob as the new measurement at time ``t`` [s]."""
        c = np.asarray(blob.centroid, dtype=np.float64)
        dt = t - self.time
        if dt > 0 and self.missed == 0:
            v = (c - self.centroid) / dt
            self.velocity = 0.5 * self.velocity + 0.5 * v
        elif self.missed:
            self.velocity = np.zeros(2)
        self.centroid = c
        self.axis = blob.a
        self.time = t
        self.missed = 0


def assign(tracks: list[ViewTrack], blobs: list[Blob], t: float, gate: float) -> list[int]:
    """Hungarian assignment of blobs to tracks; (len(tracks),) blob index or -1."""
    if not tracks:
        return []
    if not blobs:
        return [-1] * len(tracks)
    pred = np.array([tr.predict(t) for tr in tracks])
    cen = np.array([b.centroid for b in blobs])
    d = np.linalg.norm(pred[:, None, :] - cen[None, :, :], axis=2)
    lim = np.array([gate * max(tr.axis, 20.0) for tr in tracks])[:, None]
    cost = np.where(d > lim, 1e9, d)
    rows, cols = linear_sum_assignment(cost)
    out = [-1] * len(tracks)
    for r, c in zip(rows, cols, strict=True):
        if cost[r, c] < 1e9:
            out[int(r)] = int(c)
    return out


@dataclass
class HandTrack:
    """One hand followed in both views."""

    track_id: int
    left: ViewTrack
    right: ViewTrack
    age: int = 0


class StereoBlobTracker:
    """Follows one hand (the first one found) in both views.

    `step(left_blobs, right_blobs, t, F)` returns the chosen (left, right) blob indices
    (or None), whether the track is new, and whether other hand-sized hypotheses were
    present.
    """

    def __init__(self, config: TrackingConfig | None = None) -> None:
        self.config = config or TrackingConfig()
        self.track: HandTrack | None = None
        self._next_id = 0

    def reset(self) -> None:
        """Drop the current track."""
        self.track = None

    def step(
        self, left: list[Blob], right: list[Blob], t: float, fundamental: ArrayLike
    ) -> tuple[tuple[int, int] | None, bool, bool]:
        """Associate this frame's blobs with the hand track.

        Returns:
            (pair or None, new_track, several_hands).
        """
        cfg = self.config
        pairs = stereo_pairs(left, right, fundamental, cfg)
        several = len(pairs) > 1
        tr = self.track
        if tr is not None:
            il = assign([tr.left], left, t, cfg.gate)[0]
            ir = assign([tr.right], right, t, cfg.gate)[0]
            if il >= 0 and ir >= 0:
                tr.left.update(left[il], t)
                tr.right.update(right[ir], t)
                tr.age += 1
                return (il, ir), False, several
            tr.left.missed += 1
            tr.right.missed += 1
            if tr.left.missed > cfg.max_missed:
                self.track = None
            return None, False, several
        if not pairs:
            return None, False, several
        i, j, _ = pairs[0]
        if several:  # the largest consistent pair, not just the best epipolar fit
            i, j, _ = max(pairs, key=lambda p: left[p[0]].area + right[p[1]].area)
        self.track = HandTrack(
            self._next_id,
            ViewTrack(np.asarray(left[i].centroid, float), axis=left[i].a, time=t),
            ViewTrack(np.asarray(right[j].centroid, float), axis=right[j].a, time=t),
        )
        self._next_id += 1
        return (i, j), True, several
