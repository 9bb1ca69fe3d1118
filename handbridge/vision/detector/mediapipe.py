"""MediaPipe Hands as a `KeypointDetector`: its palm-detection and hand-landmark TFLite
models (from the mediapipe 0.10.21 wheel, see `models`) run on CPU by LiteRT.

Per image: the palm detector on the letterboxed image (192x192) finds palms; each palm's
box, turned so that the wrist-to-middle-MCP direction points up and enlarged (x2.6,
shifted toward the fingers), is cropped (224x224) and given to the landmark model, which
returns 21 keypoints, a presence score and the handedness. With a ``hint`` (the hand's
keypoints in an earlier frame, or the tracked hand's projection) the palm detector is
skipped: the crop is taken around the hint (x2.0), and the whole image is searched
only when no hand is present there and the caller allows it; a crop without that
fallback (a tracked hand) runs the lite landmark model (`MediaPipeConfig.track_model`,
about half the full one's time). `MediaPipeDetector.find` runs the palm detector alone:
each palm's landmark crop as a placeholder hand (`hint_from_roi`), the hint of a later
frame's `detect` (the fusion's budgeted search). Pixel coordinates follow OpenCV (integer
pixel centres).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import cv2
import numpy as np

from handbridge.errors import ConfigError, check_fractions
from handbridge.hand.joints import Side
from handbridge.vision.detector.base import N_KEYPOINTS, Detection, box_of
from handbridge.vision.detector.models import (
    INSTALL_HINT,
    LANDMARK_LITE_MODEL,
    LANDMARK_MODEL,
    PALM_MODEL,
    DetectorUnavailable,
    model_path,
)
from handbridge.vision.detector.palm import INPUT_SIZE, PalmDecodeConfig, decode_palms

LANDMARK_SIZE = 224
"""Landmark model input side [px]."""
# Landmarks the tracking crop is measured on (wrist, thumb base, the MCPs and PIPs): the
# fingertips move too much between frames to centre a crop on.
_TRACK_SUBSET = np.array([0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18])


@dataclass(frozen=True)
class MediaPipeConfig:
    """Settings of the MediaPipe backend."""

    min_palm_score: float = 0.5
    """Palms below this score are ignored."""
    min_presence: float = 0.5
    """A landmark crop whose hand-presence score is below this holds no hand."""
    max_hands: int = 2
    """At most this many palms are refined into hands per image."""
    palm_scale: float = 2.6
    """Crop side as a multiple of the palm box's longer side."""
    palm_shift: float = -0.5
    """Crop centre shift along the hand's axis, in palm-box heights (negative: toward the
    fingers)."""
    track_scale: float = 2.0
    """Crop side as a multiple of a hint's rotated keypoint box."""
    track_shift: float = -0.1
    """As `palm_shift`, for crops around a hint."""
    track_model: Literal["full", "lite"] = "lite"
    """The landmark model of crops around a tracked hand (``detect`` with ``search=False``):
    "lite" (about half the time of "full"; on the benchmark renders its 2D tips were as close,
    5.9 vs 5.7 px median, but on the capsule hand the fused tips' p90 rose from 24 to 36 mm) or
    "full"."""
    search_model: Literal["full", "lite"] = "full"
    """The landmark model of the whole-image search's palm crops and of crops that may fall
    back to it (``search=True``): "full" (MediaPipe's default) or "lite" (a search frame's
    detector CPU 26 instead of 40 ms with `FusionConfig.transfer`; on the capsule hand the
    fused tips' median rose from 7.3 to 10.4 mm, p90 from 47 to 54)."""
    num_threads: int = 1
    """LiteRT interpreter threads (per call)."""
    parallel_views: bool = True
    """The two views of a frame are detected at once, one per thread
    (`CheckedDetector.detect_views`; each thread loads its own interpreters, LiteRT releases
    the GIL while it runs): the same detections and CPU time; on this 2-core machine at a
    load of ~18 the interpreters alone ran 13-19 % faster in wall time, the detector stage as
    a whole not measurably (wall ratio 1.07)."""

    def __post_init__(self) -> None:
        check_fractions(self, ("min_palm_score", "min_presence"), "MediaPipeConfig.")
        if self.max_hands < 1:
            raise ConfigError(f"MediaPipeConfig.max_hands must be >= 1, got {self.max_hands}")
        if self.palm_scale <= 0 or self.track_scale <= 0:
            raise ConfigError("MediaPipeConfig.palm_scale and track_scale must be > 0")
        for name in ("track_model", "search_model"):
            v = getattr(self, name)
            if v not in ("full", "lite"):
                raise ConfigError(f"MediaPipeConfig.{name} {v!r} unknown; valid: 'full', 'lite'")
        if self.num_threads < 1:
            raise ConfigError(f"MediaPipeConfig.num_threads must be >= 1, got {self.num_threads}")


class Roi(NamedTuple):
    """A square, turned crop of the image.

    Attributes:
        center: (2,) [px] centre, continuous coordinates (pixel edges at integers).
        side: side length [px].
        rotation: [rad] turn of the crop's up axis from the image's, clockwise on screen.
    """

    center: np.ndarray
    side: float
    rotation: float


def _wrap(angle: float) -> float:
    return float(angle - 2 * np.pi * np.floor((angle + np.pi) / (2 * np.pi)))


def _rotation(start: np.ndarray, end: np.ndarray) -> float:
    """Turn that brings the image direction start -> end to the crop's up axis."""
    return _wrap(0.5 * np.pi - np.arctan2(-(end[1] - start[1]), end[0] - start[0]))


def _rot(r: float) -> np.ndarray:
    c, s = np.cos(r), np.sin(r)
    return np.array([[c, -s], [s, c]])


def _transform(
    center: np.ndarray, size: np.ndarray, rotation: float, scale: float, shift_y: float
) -> Roi:
    """Shift a turned box along its own up axis and make it a square, scaled."""
    shift = _rot(rotation) @ np.array([0.0, size[1] * shift_y])
    return Roi(center + shift, float(max(size[0], size[1]) * scale), rotation)


def roi_from_keypoints(keypoints: np.ndarray, scale: float, shift_y: float) -> Roi:
    """The crop around a hand's (21, 2) keypoints [px, OpenCV centres] for the next frame."""
    kp = np.asarray(keypoints, np.float64)[_TRACK_SUBSET] + 0.5
    mid = 0.5 * (0.5 * (kp[4] + kp[8]) + kp[6])  # PIP-level centre of the hand
    r = _rotation(kp[0], mid)
    # Box of the keypoints in the crop's turned axes, about their axis-aligned centre.
    c0 = 0.5 * (kp.min(axis=0) + kp.max(axis=0))
    local = (kp - c0) @ _rot(r)  # rows: R(-r) @ p
    lo, hi = local.min(axis=0), local.max(axis=0)
    center = c0 + _rot(r) @ (0.5 * (lo + hi))
    return _transform(center, hi - lo, r, scale, shift_y)


# A hand in its landmark crop, upright (wrist down, fingers up; x right, y down), in
# arbitrary units: the placeholder keypoints of `hint_from_roi` (index and ring MCPs
# symmetric about the wrist-to-middle-MCP axis, so that the crop is not turned).
_PLACEHOLDER = np.array(
    [
        [0.0, 1.0],
        [-0.35, 0.8], [-0.6, 0.55], [-0.75, 0.3], [-0.85, 0.1],
        [-0.3, 0.0], [-0.35, -0.45], [-0.37, -0.7], [-0.38, -0.9],
        [0.0, -0.05], [0.0, -0.55], [0.0, -0.82], [0.0, -1.05],
        [0.3, 0.0], [0.32, -0.45], [0.34, -0.7], [0.35, -0.9],
        [0.52, 0.12], [0.6, -0.2], [0.64, -0.4], [0.67, -0.58],
    ]
)  # fmt: skip


def hint_from_roi(roi: Roi, scale: float, shift_y: float, score: float = 1.0) -> Detection:
    """A placeholder hand (confidence 0) whose crop for the next frame
    (`roi_from_keypoints` with ``scale`` and ``shift_y``) is ``roi``: a palm's landmark
    crop carried to a later frame, or into the other view, as a hint."""
    sub = _PLACEHOLDER[_TRACK_SUBSET]
    lo, hi = sub.min(axis=0), sub.max(axis=0)
    k = roi.side / (scale * float(max(hi - lo)))
    size = (hi - lo) * k
    # the keypoints' box centre sits where `_transform`'s shift takes it to the roi centre
    local = k * (_PLACEHOLDER - 0.5 * (lo + hi)) - np.array([0.0, size[1] * shift_y])
    kp = np.asarray(roi.center) + local @ _rot(roi.rotation).T - 0.5  # -> OpenCV centres
    return Detection(
        keypoints=kp,
        confidence=np.zeros(N_KEYPOINTS),
        side="right",
        side_score=0.0,
        score=score,
        box=box_of(kp),
    )


def image_from_crop(roi: Roi, n: int) -> np.ndarray:
    """(2, 3) affine map from crop pixels (continuous, [0, n]) to image continuous pixels."""
    a = _rot(roi.rotation) * (roi.side / n)
    t = roi.center - a @ np.array([0.5 * n, 0.5 * n])
    return np.hstack([a, t[:, None]])


def _sigmoid_if_logit(x: float) -> float:
    return x if 0.0 <= x <= 1.0 else float(1.0 / (1.0 + np.exp(-x)))


class _Net(NamedTuple):
    """One loaded model: its interpreter, input tensor index, output tensor indices."""

    interpreter: Any
    input: int
    outputs: list[int]


class _Nets(NamedTuple):
    """One thread's interpreters: the palm detector, the search and tracking crops'
    landmark models (the same one when both are the same model)."""

    palm: _Net
    search: _Net
    track: _Net


class MediaPipeDetector:
    """MediaPipe Hands' two models, run on CPU by LiteRT.

    Raises:
        DetectorUnavailable: when ``ai-edge-litert`` or the model files are not installed
            (the message says how to install them).
    """

    name = "mediapipe"

    def __init__(self, config: MediaPipeConfig | None = None) -> None:
        self.config = config or MediaPipeConfig()
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError:
            raise DetectorUnavailable(
                f"the MediaPipe detector needs 'ai-edge-litert'; {INSTALL_HINT}"
            ) from None
        self._interpreter = Interpreter
        models = {"full": LANDMARK_MODEL, "lite": LANDMARK_LITE_MODEL}
        # the model files, checked once (the interpreters load them per thread)
        self._paths = (
            str(model_path(PALM_MODEL)),
            str(model_path(models[self.config.search_model])),
            str(model_path(models[self.config.track_model])),
        )
        # each calling thread's interpreters (`_Nets`): an interpreter is not shared
        # between threads, so the two views can be detected at once (`detect_pair`)
        self._local = threading.local()
        self._local.nets = self._load()
        self._decode = PalmDecodeConfig(min_score=self.config.min_palm_score)

    def _load(self) -> _Nets:
        """The interpreters of the three roles, loaded for the calling thread."""
        loaded: dict[str, _Net] = {}
        for path in self._paths:
            if path not in loaded:
                net = self._interpreter(model_path=path, num_threads=self.config.num_threads)
                net.allocate_tensors()
                loaded[path] = _Net(
                    net,
                    net.get_input_details()[0]["index"],
                    [d["index"] for d in net.get_output_details()],
                )
        return _Nets(*(loaded[p] for p in self._paths))

    def _nets(self) -> _Nets:
        """The calling thread's interpreters (loaded on its first call)."""
        nets = getattr(self._local, "nets", None)
        if nets is None:
            nets = self._local.nets = self._load()
        return nets

    @property
    def parallel_views(self) -> bool:
        """Whether `CheckedDetector.detect_views` may call this from two threads at once
        (``config.parallel_views``; the interpreters are per thread)."""
        return self.config.parallel_views

    # ------------------------------------------------------------------ stages
    def palms(self, bgr: np.ndarray) -> list[Roi]:
        """Landmark crops of the palms found in a whole BGR image, best first."""
        h, w = bgr.shape[:2]
        scale = INPUT_SIZE / max(h, w)
        rw, rh = round(w * scale), round(h * scale)
        pad = np.array([(INPUT_SIZE - rw) // 2, (INPUT_SIZE - rh) // 2])
        canvas = np.zeros((INPUT_SIZE, INPUT_SIZE, 3), np.float32)
        # resized, then turned RGB: the same pixels as the other way round, fewer of them
        small = cv2.resize(bgr, (rw, rh), interpolation=cv2.INTER_AREA)[..., ::-1]
        canvas[pad[1] : pad[1] + rh, pad[0] : pad[0] + rw] = small.astype(np.float32) / 255.0
        palm = self._nets().palm
        palm.interpreter.set_tensor(palm.input, canvas[None])
        palm.interpreter.invoke()
        outs = [palm.interpreter.get_tensor(i)[0] for i in palm.outputs]
        raw_boxes, raw_scores = (
            (outs[0], outs[1]) if outs[0].shape[-1] == 18 else (outs[1], outs[0])
        )
        found = decode_palms(raw_boxes, raw_scores, self._decode)
        rois = []
        for c, sz, kp in zip(found.centers, found.sizes, found.keypoints, strict=True):
            cen = (c * INPUT_SIZE - pad) / scale
            size = sz * INPUT_SIZE / scale
            kpi = (kp * INPUT_SIZE - pad) / scale
            r = _rotation(kpi[0], kpi[2])
            rois.append(_transform(cen, size, r, self.config.palm_scale, self.config.palm_shift))
            if len(rois) >= self.config.max_hands:
                break
        return rois

    def landmarks(self, bgr: np.ndarray, roi: Roi, tracking: bool = False) -> Detection | None:
        """The hand in one crop of a BGR image, or None when none is present
        (``tracking``: a crop around a tracked hand, run by ``config.track_model``;
        else by ``config.search_model``)."""
        n = LANDMARK_SIZE
        a = image_from_crop(roi, n)
        # cv2 maps destination pixel centres (i) to source pixel centres: shift both by
        # half a pixel between continuous and centre coordinates.
        m = a.copy()
        m[:, 2] += a[:, :2] @ np.array([0.5, 0.5]) - 0.5
        crop = cv2.warpAffine(
            bgr,
            m,
            (n, n),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
        nets = self._nets()
        net, net_in, net_out = nets.track if tracking else nets.search
        # the crop turned RGB (cropped first: the same pixels, fewer of them)
        net.set_tensor(net_in, (crop[..., ::-1].astype(np.float32) / 255.0)[None])
        net.invoke()
        outs = [np.asarray(net.get_tensor(i)).reshape(-1) for i in net_out]
        lm = next(o for o in outs if o.size == 3 * N_KEYPOINTS)  # image landmarks come first
        scalars = [float(o[0]) for o in outs if o.size == 1]
        presence = _sigmoid_if_logit(scalars[0])
        right_score = _sigmoid_if_logit(scalars[1])
        if presence < self.config.min_presence:
            return None
        uv = lm.reshape(N_KEYPOINTS, 3)[:, :2]
        img = uv @ a[:, :2].T + a[:, 2] - 0.5  # continuous -> OpenCV pixel centres
        # Checked on renders of either side: above 0.5 is a right hand in an unmirrored
        # camera image.
        side: Side = "right" if right_score > 0.5 else "left"
        side_score = right_score if side == "right" else 1.0 - right_score
        return Detection(
            keypoints=img,
            confidence=np.full(N_KEYPOINTS, presence),
            side=side,
            side_score=side_score,
            score=presence,
            box=box_of(img),
        )

    # ------------------------------------------------------------------ protocol
    def detect(
        self,
        image: np.ndarray,
        hint: Detection | None = None,
        search: bool = True,
        fallback: bool | None = None,
    ) -> list[Detection]:
        """Hands in a (H, W, 3) uint8 BGR image; around ``hint`` first when given, the
        whole image (the palm detector) when there is none or, with ``search``, when
        the crop holds no hand (``fallback``, when given, says that instead: False, a
        lost hand's crop, run by the search model, that is not searched whole)."""
        bgr = np.ascontiguousarray(image)
        whole = search if fallback is None else fallback
        if hint is not None:
            roi = roi_from_keypoints(
                hint.keypoints, self.config.track_scale, self.config.track_shift
            )
            # a tracked hand (no whole-image search wanted) is cropped for the tracking
            # model; a hint of a lost hand (its detection is used raw) for the search one
            det = self.landmarks(bgr, roi, tracking=not search)
            if det is not None or not whole:
                return [] if det is None else [det]
        out = []
        for roi in self.palms(bgr):
            det = self.landmarks(bgr, roi)
            if det is not None:
                out.append(det)
        return out

    def find(self, image: np.ndarray) -> list[Detection]:
        """Where the hands are in a (H, W, 3) uint8 BGR image, by the palm detector
        alone (about half a whole-image `detect`): each palm's landmark crop as a
        placeholder hand (`hint_from_roi`), the hint of a later `detect` (with
        ``search``, whose crop is then the one a whole-image search would take)."""
        rois = self.palms(np.ascontiguousarray(image))
        cfg = self.config
        return [hint_from_roi(r, cfg.track_scale, cfg.track_shift) for r in rois]

    def close(self) -> None:
        """Drop the interpreters (every thread's)."""
        self._local = threading.local()

    def info(self) -> dict[str, Any]:
        """What runs (for logs)."""
        return {
            "backend": self.name,
            "threads": self.config.num_threads,
            "track_model": self.config.track_model,
        }
