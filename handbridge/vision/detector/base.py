"""The per-view keypoint detector contract: `Detection`, `KeypointDetector`, `sanitize`.

A detector turns one camera image into zero or more hands, each 21 2D keypoints in
MediaPipe order (0 wrist; 1-4 thumb; 5-8 index; 9-12 middle; 13-16 ring; 17-20 little)
in OpenCV's integer-pixel-centre convention [px], with a confidence per keypoint, the
hand's side and a presence score. Whatever a backend returns passes through `sanitize`
(via `CheckedDetector`), the one place where garbage (NaN, keypoints far outside the
image, scores outside [0, 1]) is repaired or rejected.
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Final, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import VisionError
from handbridge.hand.joints import SIDES, Side

N_KEYPOINTS: Final = 21
"""Keypoints per hand (MediaPipe order)."""

OUTSIDE_MARGIN: Final = 0.25
"""A keypoint farther outside the image than this fraction of the hand's box size is
garbage: the detection is rejected (a hand leaving the view stays within it)."""

MIN_INSIDE: Final = 6
"""Fewer keypoints inside the image than this: the detection is rejected."""


def _frozen(a: ArrayLike, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    if arr.shape != shape:
        raise VisionError(f"Detection.{name} must have shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Detection:
    """One hand found by a detector in one image.

    Attributes:
        keypoints: (21, 2) [px] keypoints in MediaPipe order, OpenCV pixel centres.
        confidence: (21,) in [0, 1]: trust in each keypoint (0 for one outside the image).
        side: the hand's side as the detector classified it (``"right"`` or ``"left"``).
        side_score: in [0, 1], the detector's confidence in `side`.
        score: in [0, 1], the detector's confidence that this is a hand.
        box: (4,) [px] ``u0, v0, u1, v1`` of the keypoints' axis-aligned box.
    """

    keypoints: np.ndarray
    confidence: np.ndarray
    side: Side
    side_score: float
    score: float
    box: np.ndarray

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise VisionError(f"Detection.side {self.side!r} invalid; valid: 'left', 'right'")
        object.__setattr__(
            self, "keypoints", _frozen(self.keypoints, (N_KEYPOINTS, 2), "keypoints")
        )
        object.__setattr__(
            self, "confidence", _frozen(self.confidence, (N_KEYPOINTS,), "confidence")
        )
        object.__setattr__(self, "box", _frozen(self.box, (4,), "box"))
        object.__setattr__(self, "side_score", float(self.side_score))
        object.__setattr__(self, "score", float(self.score))

    @property
    def size(self) -> float:
        """The box's longer side [px]."""
        return float(max(self.box[2] - self.box[0], self.box[3] - self.box[1]))


def box_of(keypoints: np.ndarray) -> np.ndarray:
    """(4,) ``u0, v0, u1, v1`` [px] of (N, 2) keypoints."""
    return np.array([*keypoints.min(axis=0), *keypoints.max(axis=0)], dtype=np.float64)


def sanitize(det: Detection, image_shape: tuple[int, ...]) -> Detection | None:
    """A backend's detection made safe to use, or None when it is garbage.

    Rejected: any non-finite keypoint, confidence or score; a keypoint more than
    `OUTSIDE_MARGIN` box sizes outside the image; fewer than `MIN_INSIDE` keypoints in
    the image; a degenerate (zero-size) box. Repaired: confidences and scores clipped to
    [0, 1]; keypoints outside the image get confidence 0; the box is recomputed from the
    keypoints.

    Args:
        det: what the backend returned.
        image_shape: shape of the image it was found in, ``(H, W, ...)``.
    """
    h, w = int(image_shape[0]), int(image_shape[1])
    kp = det.keypoints
    finite = bool(
        np.isfinite(kp).all()
        and np.isfinite(det.confidence).all()
        and np.isfinite([det.score, det.side_score]).all()
    )
    if not finite:
        return None
    box = box_of(kp)
    size = float(max(box[2] - box[0], box[3] - box[1]))
    if size < 1.0:
        return None
    lo = np.array([-0.5, -0.5])
    hi = np.array([w - 0.5, h - 0.5])
    margin = OUTSIDE_MARGIN * size
    if bool(((kp < lo - margin) | (kp > hi + margin)).any()):
        return None
    inside = ((kp >= lo) & (kp <= hi)).all(axis=1)
    if int(inside.sum()) < MIN_INSIDE:
        return None
    conf = np.where(inside, np.clip(det.confidence, 0.0, 1.0), 0.0)
    return Detection(
        keypoints=kp,
        confidence=conf,
        side=det.side,
        side_score=float(np.clip(det.side_score, 0.0, 1.0)),
        score=float(np.clip(det.score, 0.0, 1.0)),
        box=box,
    )


@runtime_checkable
class KeypointDetector(Protocol):
    """Finds hands in one image.

    ``hint`` is an earlier detection of the hand in the same camera (the last frame's,
    or the tracked hand's projection): a backend may look only around it (a crop) and
    fall back to a search of the whole image when the hand is not there, unless
    ``search`` is False (a tracked hand: the whole-image search, MediaPipe's palm
    detector, is the costly part). A backend may also offer ``find(image)``: where the
    hands are, cheaper than `detect` (MediaPipe: the palm detector alone), as
    `Detection`s whose keypoints are placeholders (confidence 0) that serve only as the
    next frame's hints (`CheckedDetector.find`).
    """

    name: str

    def detect(
        self, image: np.ndarray, hint: Detection | None = None, search: bool = True
    ) -> list[Detection]:
        """Hands in a (H, W, 3) uint8 BGR image, best first."""
        ...

    def close(self) -> None:
        """Release the backend's resources."""
        ...


def _checked_image(image: np.ndarray) -> np.ndarray:
    """``image`` as an (H, W, 3) uint8 array.

    Raises:
        VisionError: naming its shape and dtype otherwise.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise VisionError(
            f"detector input must be an (H, W, 3) uint8 BGR image, got shape "
            f"{img.shape} dtype {img.dtype}"
        )
    return img


class CheckedDetector:
    """Wraps any `KeypointDetector` so that all it returns passes through `sanitize`.

    Counts what was rejected (`rejected`), for diagnostics.
    """

    def __init__(self, backend: KeypointDetector) -> None:
        self.backend = backend
        self.name = backend.name
        self.rejected = 0
        # the thread of the second view (`detect_views`), started on first use
        self._pool: ThreadPoolExecutor | None = None
        # a backend written before ``search`` existed takes (image, hint) only: it always
        # searches the whole image on a miss
        try:
            params = inspect.signature(backend.detect).parameters
        except (TypeError, ValueError):
            params = {}  # type: ignore[assignment]
        kwargs = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
        self._takes_search = "search" in params or kwargs
        # a backend that takes ``fallback`` can be told not to search the whole image
        # when a crop holds no hand, even for a lost hand (``search``: its crop model)
        self._takes_fallback = "fallback" in params or kwargs

    def detect(
        self, image: np.ndarray, hint: Detection | None = None, search: bool = True
    ) -> list[Detection]:
        """The backend's detections in ``image``, sanitised, best (highest score) first
        (``search``: see `KeypointDetector`)."""
        img = _checked_image(image)
        return self._sanitized(self._found(img, hint, search), img.shape)

    def detect_views(
        self,
        images: Sequence[np.ndarray],
        hints: Sequence[Detection | None],
        search: bool = True,
        fallback: bool | None = None,
    ) -> list[list[Detection]]:
        """`detect` on each view's image with its hint; the views at once, one per
        thread, when the backend says it can (``parallel_views``: its own models per
        calling thread), else one after the other. ``fallback`` False: a crop that
        holds no hand is not searched whole (for a backend that takes ``fallback``;
        None: as ``search`` says)."""
        imgs = [_checked_image(im) for im in images]
        if len(imgs) < 2 or not getattr(self.backend, "parallel_views", False):
            found = [
                self._found(im, h, search, fallback) for im, h in zip(imgs, hints, strict=True)
            ]
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(
                    max_workers=len(imgs) - 1, thread_name_prefix="detector-view"
                )
            rest = [
                self._pool.submit(self._found, im, h, search, fallback)
                for im, h in zip(imgs[1:], hints[1:], strict=True)
            ]
            found = [
                self._found(imgs[0], hints[0], search, fallback),
                *(f.result() for f in rest),
            ]
        return [self._sanitized(f, im.shape) for f, im in zip(found, imgs, strict=True)]

    @property
    def finds_placeholders(self) -> bool:
        """Whether `find` gives placeholder hands (the backend has its own ``find``),
        which pair with nothing, rather than whole-image detections."""
        return getattr(self.backend, "find", None) is not None

    def find(self, image: np.ndarray) -> list[Detection]:
        """Where the hands are in ``image``, sanitised, in the backend's order: its
        ``find`` when it has one (placeholder keypoints of confidence 0, a hint for a
        later `detect`), else its whole-image `detect`."""
        img = _checked_image(image)
        find = getattr(self.backend, "find", None)
        if find is None:
            return self._sanitized(self._found(img, None, True), img.shape)
        out = []
        for det in find(img):
            ok = sanitize(det, img.shape)
            if ok is None:
                self.rejected += 1
            else:
                out.append(ok)
        return out

    def _found(
        self,
        img: np.ndarray,
        hint: Detection | None,
        search: bool,
        fallback: bool | None = None,
    ) -> list[Detection]:
        """The backend's raw detections."""
        if fallback is not None and self._takes_fallback:
            return list(self.backend.detect(img, hint, search=search, fallback=fallback))  # type: ignore[call-arg]
        if self._takes_search:
            return list(self.backend.detect(img, hint, search=search))
        return list(self.backend.detect(img, hint))

    def _sanitized(self, found: list[Detection], shape: tuple[int, ...]) -> list[Detection]:
        """``found`` through `sanitize` (rejects counted), best first."""
        out: list[Detection] = []
        for det in found:
            ok = sanitize(det, shape)
            if ok is None:
                self.rejected += 1
            else:
                out.append(ok)
        out.sort(key=lambda d: -d.score)
        return out

    def close(self) -> None:
        """Close the backend (and the views' thread)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self.backend.close()

    def __enter__(self) -> CheckedDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def detection_from_keypoints(
    keypoints: ArrayLike, side: Side, score: float = 1.0, confidence: Sequence[float] | None = None
) -> Detection:
    """A `Detection` built from (21, 2) keypoints [px] (e.g. a projected model, as a hint)."""
    kp = np.asarray(keypoints, dtype=np.float64).reshape(N_KEYPOINTS, 2)
    conf = np.ones(N_KEYPOINTS) if confidence is None else np.asarray(confidence, np.float64)
    return Detection(kp, conf, side, 1.0, score, box_of(kp))
