"""Real skin for the skin model: frames of a real hand video labelled by a keypoint
detector, counted into histograms, blended with a model trained on renders, scored on
frames it did not see.

Each frame's hand is found by the detector (`handbridge.vision.detector`); its keypoints
label the frame (`hand_labels.skin_labels`: skin on the palm and along the finger bones,
non-skin well outside the hand, the forearm and a band around the hand unlabelled). The
frames split into a training and a held-out set (`split_frames`: even/odd frames, or the
first/second half); `count_video` counts the training frames' chroma histograms and
`blend` mixes them with a rendered model's, the real frames holding ``weight`` of the
probability mass; `score_video` gives the held-out precision and recall. Used by
``handbridge skin train --video``; `benchmarks/bench_real_images.py` reports the result.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Final, Literal, NamedTuple, get_args

import numpy as np

from handbridge.errors import ConfigError, SourceError, choices
from handbridge.vision.detector.base import KeypointDetector
from handbridge.vision.hand_labels import (
    LabelConfig,
    SkinLabels,
    label_precision_recall,
    skin_labels,
)
from handbridge.vision.skin import SkinModel, chroma_histogram

Split = Literal["even", "odd", "first", "second", "all"]
SPLITS: Final[tuple[str, ...]] = get_args(Split)
"""How a video's frames divide into training and held-out frames: ``even`` (train on
even frame numbers, hold out the odd ones), ``odd``, ``first`` (train on the first half),
``second``, ``all`` (train on every frame, hold none out)."""


def split_frames(count: int, split: str) -> tuple[np.ndarray, np.ndarray]:
    """``(train, held_out)`` frame numbers of a video of ``count`` frames.

    Raises:
        ConfigError: an unknown ``split`` (naming the valid ones) or ``count`` < 2.
    """
    if split not in SPLITS:
        raise ConfigError(f"unknown frame split {split!r}; valid: {choices(SPLITS)}")
    if count < 2:
        raise ConfigError(f"a video split needs at least 2 frames, got {count}")
    idx = np.arange(count)
    if split == "all":
        return idx, idx[:0]
    if split in ("even", "odd"):
        train = idx % 2 == (0 if split == "even" else 1)
    else:
        train = (idx < count // 2) == (split == "first")
    return idx[train], idx[~train]


def video_frame_count(path: str | Path) -> int:
    """Frames of a video file (decoded and counted: headers can be wrong)."""
    return sum(1 for _ in read_frames(path, None))


def read_frames(
    path: str | Path, frames: Sequence[int] | np.ndarray | None
) -> Iterator[tuple[int, np.ndarray]]:
    """``(frame number, (H, W, 3) uint8 BGR image)`` of the chosen frames of a video
    (all of them for None), in order.

    Raises:
        SourceError: a missing or undecodable file.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise SourceError(f"video {str(p)!r} does not exist")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        cap.release()
        raise SourceError(f"cannot open video {str(p)!r} (not a video OpenCV decodes)")
    want = None if frames is None else {int(i) for i in frames}
    last = -1 if want is None else max(want, default=-1)
    try:
        i = 0
        while want is None or i <= last:
            if want is None or i in want:
                ok, image = cap.read()
                if not ok:
                    break
                yield i, image
            elif not cap.grab():
                break
            i += 1
    finally:
        cap.release()


class LabelledFrame(NamedTuple):
    """One video frame and what the detector's keypoints say about it.

    Attributes:
        frame: frame number.
        image: (H, W, 3) uint8 BGR.
        keypoints: (21, 2) [px] the detected hand's keypoints, or None (no hand found).
        labels: the frame's skin labels, or None (no hand found).
    """

    frame: int
    image: np.ndarray
    keypoints: np.ndarray | None
    labels: SkinLabels | None


def label_frames(
    path: str | Path,
    detector: KeypointDetector,
    frames: Sequence[int] | np.ndarray | None,
    config: LabelConfig | None = None,
) -> Iterator[LabelledFrame]:
    """The chosen frames of a video, each labelled from its best detected hand."""
    for i, image in read_frames(path, frames):
        found = detector.detect(image)
        if not found:
            yield LabelledFrame(i, image, None, None)
            continue
        kp = np.asarray(found[0].keypoints)
        yield LabelledFrame(i, image, kp, skin_labels(kp, image.shape[:2], config))


class RealCounts(NamedTuple):
    """Chroma histograms of labelled real frames.

    Attributes:
        skin_hist: (b_cr, b_cb) counts of skin-labelled pixels.
        nonskin_hist: (b_cr, b_cb) counts of non-skin-labelled pixels.
        frames: frames counted (a hand found).
        missed: frames without a detected hand (not counted).
    """

    skin_hist: np.ndarray
    nonskin_hist: np.ndarray
    frames: int
    missed: int


def count_video(
    path: str | Path,
    detector: KeypointDetector,
    frames: Sequence[int] | np.ndarray,
    bins: tuple[int, int] = (64, 64),
    config: LabelConfig | None = None,
) -> RealCounts:
    """Count the skin and non-skin histograms of the chosen frames of a video."""
    s = np.zeros(bins, np.float64)
    n = np.zeros(bins, np.float64)
    used = missed = 0
    for fr in label_frames(path, detector, frames, config):
        if fr.labels is None:
            missed += 1
            continue
        s += chroma_histogram(fr.image, fr.labels.skin, bins)
        n += chroma_histogram(fr.image, fr.labels.nonskin, bins)
        used += 1
    return RealCounts(s, n, used, missed)


def blend(rendered: SkinModel, real: RealCounts, weight: float) -> SkinModel:
    """A model whose histograms hold ``weight`` of their mass from the real frames and
    the rest from the rendered model's (each normalised first); the prior is blended
    the same way; the total counts (the Laplace term's scale) are the two sets' sums.

    Raises:
        ConfigError: ``weight`` outside [0, 1], histograms of different bins, or real
            counts without skin or non-skin pixels.
    """
    if not 0.0 <= weight <= 1.0:
        raise ConfigError(f"real-frame weight must be in [0, 1], got {weight}")
    rs, rn = np.asarray(real.skin_hist, float), np.asarray(real.nonskin_hist, float)
    if rs.shape != rendered.skin_hist.shape or rn.shape != rs.shape:
        raise ConfigError(
            f"real histograms {rs.shape} and the rendered model's {rendered.skin_hist.shape} "
            "differ in bins"
        )
    if rs.sum() <= 0 or rn.sum() <= 0:
        raise ConfigError("the real frames gave no skin or no non-skin pixels to count")
    ms, mn = rendered.skin_hist, rendered.nonskin_hist
    w = float(weight)
    skin = ((1 - w) * ms / ms.sum() + w * rs / rs.sum()) * (ms.sum() + rs.sum())
    non = ((1 - w) * mn / mn.sum() + w * rn / rn.sum()) * (mn.sum() + rn.sum())
    prior = (1 - w) * rendered.prior + w * float(rs.sum() / (rs.sum() + rn.sum()))
    return SkinModel(skin, non, rendered.colour_space, prior, rendered.smooth)


class RealScore(NamedTuple):
    """Skin precision and recall on labelled real frames (means over frames).

    Attributes:
        precision: of the whole-image skin mask, over the labelled pixels it marks.
        recall: of the skin-labelled pixels.
        frames: frames scored (a hand found).
    """

    precision: float
    recall: float
    frames: int


def score_frames(models: Sequence[SkinModel], frames: Sequence[LabelledFrame]) -> list[RealScore]:
    """Each model's `RealScore` on labelled frames (those without a hand skipped)."""
    out = []
    for model in models:
        pr = [
            label_precision_recall(model.segment(fr.image), fr.labels)
            for fr in frames
            if fr.labels is not None
        ]
        a = np.array(pr) if pr else np.full((1, 2), np.nan)
        out.append(RealScore(float(a[:, 0].mean()), float(a[:, 1].mean()), len(pr)))
    return out


__all__ = [
    "SPLITS",
    "LabelledFrame",
    "RealCounts",
    "RealScore",
    "Split",
    "blend",
    "count_video",
    "label_frames",
    "read_frames",
    "score_frames",
    "split_frames",
    "video_frame_count",
]
