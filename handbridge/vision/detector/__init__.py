"""A learned per-view hand keypoint detector (MediaPipe Hands) and its stereo pairing.

`make_detector("auto" | "mediapipe" | "none")` gives a `KeypointDetector` (or None);
`pair_detections` pairs the two views' hands and triangulates their 21 keypoints with a
per-keypoint 3D uncertainty. The MediaPipe backend needs the ``[vision]`` extra and its
model files (``python -m handbridge.vision.detector install``); without them
``auto`` gives None and the contour tracker runs alone. Heavy modules (the LiteRT
runtime) load only when a detector is made.
"""

from handbridge.vision.detector.base import (
    N_KEYPOINTS,
    CheckedDetector,
    Detection,
    KeypointDetector,
    box_of,
    detection_from_keypoints,
    sanitize,
)
from handbridge.vision.detector.factory import (
    DETECTORS,
    DetectorName,
    UnknownDetector,
    check_detector_name,
    make_detector,
)
from handbridge.vision.detector.models import DetectorUnavailable, cache_dir, missing_models
from handbridge.vision.detector.stereo import (
    PAIR_REASONS,
    StereoDetection,
    StereoDetectionConfig,
    StereoPairing,
    pair_detections,
    triangulate_pair,
)

__all__ = [
    "DETECTORS",
    "N_KEYPOINTS",
    "PAIR_REASONS",
    "CheckedDetector",
    "Detection",
    "DetectorName",
    "DetectorUnavailable",
    "KeypointDetector",
    "StereoDetection",
    "StereoDetectionConfig",
    "StereoPairing",
    "UnknownDetector",
    "box_of",
    "cache_dir",
    "check_detector_name",
    "detection_from_keypoints",
    "make_detector",
    "missing_models",
    "pair_detections",
    "sanitize",
    "triangulate_pair",
]
