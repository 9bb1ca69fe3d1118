"""Decoding of MediaPipe's palm detector: SSD anchors, box and keypoint decoding, and
weighted non-maximum suppression, in numpy.

The palm model (192x192 input) predicts, for each of 2016 anchors, a box (centre offset
and size) and 7 palm keypoints (0 the wrist centre, 2 the middle finger's MCP, ...) in
input pixels relative to the anchor, and a logit. The anchor layout and decoding scales
are those of MediaPipe's palm-detection graph (4 layers, strides 8, 16, 16, 16, two
anchors per cell, fixed unit size). Coordinates here are normalised to the model input
([0, 1], pixel edges at 0 and 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Final, NamedTuple

import numpy as np

INPUT_SIZE: Final = 192
"""Palm model input side [px]."""
STRIDES: Final = (8, 16, 16, 16)
"""Feature-map strides of the anchor layers [px]."""
ANCHORS_PER_LAYER: Final = 2
"""Anchors per cell and layer (one aspect ratio plus the interpolated scale)."""
N_PALM_KEYPOINTS: Final = 7
"""Keypoints the palm model predicts per box."""


@dataclass(frozen=True)
class PalmDecodeConfig:
    """Thresholds of palm decoding."""

    min_score: float = 0.5
    """A box below this score (after the sigmoid) is dropped."""
    nms_iou: float = 0.3
    """Boxes overlapping more than this (intersection over union) merge."""
    logit_clip: float = 100.0
    """Logits are clipped to +-this before the sigmoid."""


class PalmBoxes(NamedTuple):
    """Palms found in the model input, best first (normalised input coordinates).

    Attributes:
        centers: (N, 2) box centres.
        sizes: (N, 2) box width and height.
        keypoints: (N, 7, 2) palm keypoints.
        scores: (N,) in [0, 1].
    """

    centers: np.ndarray
    sizes: np.ndarray
    keypoints: np.ndarray
    scores: np.ndarray


@lru_cache(maxsize=1)
def anchor_centers() -> np.ndarray:
    """(2016, 2) anchor centres, normalised, in the model's output order."""
    out = []
    i = 0
    while i < len(STRIDES):
        stride = STRIDES[i]
        # Consecutive layers of one stride share their cells: their anchors interleave.
        same = 1
        while i + same < len(STRIDES) and STRIDES[i + same] == stride:
            same += 1
        n = int(np.ceil(INPUT_SIZE / stride))
        ys, xs = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
        cells = np.stack([xs.ravel(), ys.ravel()], axis=1)  # (n*n, 2)
        out.append(np.repeat(cells, ANCHORS_PER_LAYER * same, axis=0))
        i += same
    anchors = np.concatenate(out)
    anchors.setflags(write=False)
    return anchors


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Intersection over union of one (4,) x0 y0 x1 y1 box with (N, 4) boxes."""
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[2], boxes[:, 2])
    y1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return np.asarray(inter / np.maximum(area + areas - inter, 1e-12))


def decode_palms(
    raw_boxes: np.ndarray, raw_scores: np.ndarray, config: PalmDecodeConfig | None = None
) -> PalmBoxes:
    """Decode the palm model's two outputs and merge overlapping boxes.

    Args:
        raw_boxes: (2016, 18) box offsets, sizes and keypoint offsets [input px].
        raw_scores: (2016,) or (2016, 1) logits.
        config: thresholds.
    """
    cfg = config or PalmDecodeConfig()
    raw = np.asarray(raw_boxes, dtype=np.float64).reshape(-1, 4 + 2 * N_PALM_KEYPOINTS)
    logits = np.clip(
        np.asarray(raw_scores, np.float64).reshape(-1), -cfg.logit_clip, cfg.logit_clip
    )
    scores = 1.0 / (1.0 + np.exp(-logits))
    keep = np.flatnonzero(scores >= cfg.min_score)
    if len(keep) == 0:
        return PalmBoxes(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 7, 2)), np.zeros(0))
    anchors = anchor_centers()[keep]  # (K, 2)
    r = raw[keep] / INPUT_SIZE
    centers = r[:, 0:2] + anchors
    sizes = r[:, 2:4]
    kps = r[:, 4:].reshape(-1, N_PALM_KEYPOINTS, 2) + anchors[:, None, :]
    s = scores[keep]
    boxes = np.concatenate([centers - sizes / 2, centers + sizes / 2], axis=1)  # (K, 4)
    order = np.argsort(-s, kind="stable")
    remaining = order
    out_c, out_s, out_k, out_p = [], [], [], []
    while len(remaining):
        top = remaining[0]
        overlap = _iou(boxes[top], boxes[remaining]) > cfg.nms_iou
        group = remaining[overlap]
        w = s[group] / s[group].sum()
        out_c.append(w @ centers[group])
        out_s.append(w @ sizes[group])
        out_k.append(np.tensordot(w, kps[group], axes=1))
        out_p.append(s[top])
        remaining = remaining[~overlap]
    return PalmBoxes(np.array(out_c), np.array(out_s), np.array(out_k), np.array(out_p))
