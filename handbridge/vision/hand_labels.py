"""What a detector's 21 keypoints say about a real image: skin labels, the hand's extent,
an open hand, and how well the contour's fingertips agree with them.

Real images have no rendered ground truth; a learned detector's keypoints
(`handbridge.vision.detector`) stand in for it where they are reliable:

- `skin_labels`: skin = the palm polygon (wrist, thumb CMC and MCP, the four knuckles)
  and a band of ``bone_width`` finger widths along every finger bone; non-skin = beyond
  ``nonskin_margin`` finger widths of the keypoints' hull, except a band along the
  forearm (skin the keypoints do not cover). Pixels in between are unlabelled. For
  training the skin model on real frames and scoring it (`label_precision_recall`).
- `on_hand`: the hand's extent, the keypoints' hull dilated by ``truth_margin`` finger
  widths (no wrist cut: the heel of the palm counts), for the fraction of a skin mask
  that lies on the hand.
- `is_open_hand`: all five fingers straight and apart in the image (the contour can see
  every tip).
- `match_tips`: the contour's fingertip candidates paired with the detector's tips.

Keypoints: (21, 2) [px], MediaPipe order, OpenCV pixel centres.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from handbridge.errors import ConfigError
from handbridge.vision.hand_region import (
    MCPS,
    TIPS,
    WRIST,
    HandRegion,
    HandRegionConfig,
    finger_width,
    hand_region,
)

_FINGERS = np.arange(1, 21).reshape(5, 4)
"""Keypoints of each finger, base to tip (thumb: CMC, MCP, IP, tip)."""
_PALM = np.array([0, 1, 2, 5, 9, 13, 17])
"""The palm polygon's keypoints."""


@dataclass(frozen=True)
class LabelConfig:
    """How keypoints label a real image."""

    bone_width: float = 0.5
    """[finger widths] the skin band along each finger bone (under 1: the keypoints' error keeps
    it on the finger)."""
    nonskin_margin: float = 3.0
    """[finger widths] pixels farther than this from the keypoints' hull are non-skin (unless on
    the forearm)."""
    forearm_width: float = 1.0
    """[palm widths] the forearm band beyond the wrist left unlabelled (its half-width; the
    forearm is skin the keypoints do not cover)."""
    truth_margin: float = 1.0
    """[finger widths] the hand's extent for `on_hand`."""
    straight: float = 0.9
    """A finger is straight when its tip-to-base distance is at least this fraction of its bones'
    total length (`is_open_hand`)."""
    spread: float = 1.2
    """[finger widths] the centre lines of neighbouring fingers' two outer bones at least this
    far apart (`is_open_hand`: the silhouette shows each)."""

    def __post_init__(self) -> None:
        for name in ("bone_width", "nonskin_margin", "forearm_width", "truth_margin", "spread"):
            v = getattr(self, name)
            if not 0.0 <= v <= 20.0:
                raise ConfigError(f"LabelConfig.{name} must be in 0..20, got {v}")
        if not 0.0 < self.straight <= 1.0:
            raise ConfigError(f"LabelConfig.straight must be in (0, 1], got {self.straight}")
        if self.nonskin_margin <= self.truth_margin:
            raise ConfigError(
                f"LabelConfig.nonskin_margin ({self.nonskin_margin}) must exceed "
                f"truth_margin ({self.truth_margin})"
            )


class SkinLabels(NamedTuple):
    """A real image's skin labels (see `skin_labels`).

    Attributes:
        skin: (h, w) bool certainly skin.
        nonskin: (h, w) bool certainly not skin.
    """

    skin: np.ndarray
    nonskin: np.ndarray


def _kp(keypoints: ArrayLike) -> np.ndarray:
    return np.asarray(keypoints, dtype=np.float64).reshape(21, 2)


def on_hand(keypoints: ArrayLike, config: LabelConfig | None = None) -> HandRegion:
    """The hand's extent (the hull dilated by ``truth_margin`` finger widths, uncut)."""
    cfg = config or LabelConfig()
    r = hand_region(keypoints, HandRegionConfig(margin=cfg.truth_margin))
    return HandRegion(r.hull, r.radius, r.finger_width, r.wrist, np.zeros(2))


def skin_labels(
    keypoints: ArrayLike, shape: tuple[int, int], config: LabelConfig | None = None
) -> SkinLabels:
    """Skin and non-skin pixels of an (h, w) image from its hand's keypoints."""
    cfg = config or LabelConfig()
    kp = _kp(keypoints)
    h, w = int(shape[0]), int(shape[1])
    width = finger_width(kp)
    skin = np.zeros((h, w), np.uint8)
    shift = 4
    fixed = np.rint(kp * (1 << shift)).astype(np.int32)
    palm = cv2.convexHull(fixed[_PALM].reshape(-1, 1, 2))
    cv2.fillConvexPoly(skin, palm, 1, cv2.LINE_8, shift)
    thick = max(round(cfg.bone_width * width), 1)
    for finger in _FINGERS:
        chain = np.concatenate([[WRIST if finger[0] == 1 else finger[0]], finger])
        for a, b in itertools.pairwise(chain.tolist()):
            cv2.line(skin, tuple(fixed[a]), tuple(fixed[b]), 1, thick, cv2.LINE_8, shift)
    near = hand_region(kp, HandRegionConfig(margin=cfg.nonskin_margin))
    far = ~HandRegion(near.hull, near.radius, width, near.wrist, np.zeros(2)).mask((h, w))
    axis = kp[MCPS].mean(axis=0) - kp[WRIST]
    length = float(np.linalg.norm(axis))
    if length > 0:
        n = axis / length
        palm_w = float(np.linalg.norm(kp[5] - kp[17])) + width
        rows, cols = np.mgrid[0:h, 0:w]
        du = cols - kp[WRIST, 0]
        dv = rows - kp[WRIST, 1]
        along = du * n[0] + dv * n[1]
        across = np.abs(du * -n[1] + dv * n[0])
        forearm = (along < 0) & (across <= cfg.forearm_width * palm_w - 0.5 * along)
        far &= ~forearm
    return SkinLabels(skin.view(bool), far)


def label_precision_recall(predicted: np.ndarray, labels: SkinLabels) -> tuple[float, float]:
    """Pixel precision and recall of a skin mask against `SkinLabels` (unlabelled pixels
    ignored): precision over the labelled pixels it marks, recall over the skin ones."""
    p = np.asarray(predicted, bool)
    tp = float(np.count_nonzero(p & labels.skin))
    fp = float(np.count_nonzero(p & labels.nonskin))
    n_skin = float(np.count_nonzero(labels.skin))
    return (tp / (tp + fp) if tp + fp else 1.0), (tp / n_skin if n_skin else 1.0)


def is_open_hand(keypoints: ArrayLike, config: LabelConfig | None = None) -> bool:
    """All five fingers straight (tip-to-base distance at least ``straight`` of the bones'
    length) and neighbouring fingers at least ``spread`` finger widths apart."""
    cfg = config or LabelConfig()
    kp = _kp(keypoints)
    for finger in _FINGERS:
        pts = kp[finger[1:]] if finger[0] == 1 else kp[finger]  # thumb from its MCP
        bones = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        if bones <= 0 or np.linalg.norm(pts[-1] - pts[0]) < cfg.straight * bones:
            return False
    # neighbouring fingers apart along their outer two bones (centre lines), so that
    # the silhouette shows each finger: sampled polylines' closest approach
    s = np.linspace(0.0, 1.0, 8)[:, None]
    distal = [
        np.concatenate([kp[f[1]] + s * (kp[f[2]] - kp[f[1]]), kp[f[2]] + s * (kp[f[3]] - kp[f[2]])])
        for f in _FINGERS
    ]
    gaps = [
        float(np.linalg.norm(a[:, None] - b[None], axis=2).min())
        for a, b in itertools.pairwise(distal)
    ]
    return min(gaps) >= cfg.spread * finger_width(kp)


class TipMatch(NamedTuple):
    """The contour's fingertip candidates paired with the detector's five tips.

    Attributes:
        distance: (5,) [px] from each detected tip to its candidate's apex; NaN: none
            within the gate.
        candidate: (5,) index of each detected tip's candidate, -1: none.
    """

    distance: np.ndarray
    candidate: np.ndarray


def match_tips(keypoints: ArrayLike, apex: ArrayLike, gate: float) -> TipMatch:
    """Pair the detector's five tips with (K, 2) [px] candidate apexes one to one
    (least total distance), pairs farther than ``gate`` [px] dropped."""
    d_tips = _kp(keypoints)[TIPS]
    a = np.asarray(apex, np.float64).reshape(-1, 2)
    dist = np.full(5, np.nan)
    cand = np.full(5, -1)
    if len(a):
        cost = np.linalg.norm(d_tips[:, None] - a[None], axis=2)  # (5, K)
        rows, cols = linear_sum_assignment(np.minimum(cost, 10.0 * gate))
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if cost[r, c] <= gate:
                dist[r], cand[r] = cost[r, c], c
    return TipMatch(dist, cand)


__all__ = [
    "LabelConfig",
    "SkinLabels",
    "TipMatch",
    "is_open_hand",
    "label_precision_recall",
    "match_tips",
    "on_hand",
    "skin_labels",
]
