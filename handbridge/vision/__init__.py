"""Perception: skin colour, hand blobs and tracking, contours, fingertips, stereo contour
matching (DTW / ICP), triangulation, palm pose and 3D filtering, wired by `HandTracker`.

The stages `HandTracker` composes, in a frame's order: `views` (per camera: skin, blobs,
region, contour, fingertip candidates), `tracking` (blob tracks and stereo pairs),
`matching` (contour correspondences), `association` (tips linked, triangulated, named),
`estimate` (palm pose, 3D filtering: the frame's `HandEstimate`), `fit_driver` (the
silhouette model fit of `model_fit` over frames; `tip_verdict` says which of its tips are
reported); `tracker_config` holds the settings.

Units: pixels for image quantities, metres for 3D ones (left camera frame, OpenCV axes),
seconds for time. The tracker never imports the renderer (it must not see ground truth).
"""

from handbridge.hand.joints import HAND_COUNTS, HAND_SIDES
from handbridge.vision.bimanual import (
    BimanualConfig,
    BimanualObservation,
    BimanualTracker,
    check_hands,
)
from handbridge.vision.blobs import Blob, ellipse_from_moments, find_blobs
from handbridge.vision.contours import extract_contour, resample_closed, signed_area
from handbridge.vision.filters import FilterConfig, PointFilter
from handbridge.vision.fingertips import (
    FingertipConfig,
    TipCandidates,
    detect_fingertips,
    fit_circles,
    k_curvature,
    order_five,
)
from handbridge.vision.hand_assignment import AssignmentConfig
from handbridge.vision.hand_size import HandSizeConfig, HandSizeEstimator, calibrate_profile
from handbridge.vision.matching import (
    METHODS,
    ContourMatch,
    MatchConfig,
    match_contours,
    match_dtw,
    match_icp,
)
from handbridge.vision.model_fit import (
    MODEL_FIT_CONFIDENCE,
    MODEL_HIDDEN_CONFIDENCE,
    FitResult,
    ModelFitConfig,
    PartialFit,
    SilhouetteFitter,
)
from handbridge.vision.observation import FLAGS, HandObservation, ViewData
from handbridge.vision.palm import PalmConfig, PalmEstimate, estimate_palm
from handbridge.vision.skin import (
    AdaptiveSkin,
    SkinConfig,
    SkinModel,
    default_model_path,
    hysteresis,
    precision_recall,
)
from handbridge.vision.tracker import HandTracker, check_image
from handbridge.vision.tracker_config import TrackerConfig
from handbridge.vision.tracking import StereoBlobTracker, TrackingConfig, stereo_pairs

__all__ = [
    "FLAGS",
    "HAND_COUNTS",
    "HAND_SIDES",
    "METHODS",
    "MODEL_FIT_CONFIDENCE",
    "MODEL_HIDDEN_CONFIDENCE",
    "AdaptiveSkin",
    "AssignmentConfig",
    "BimanualConfig",
    "BimanualObservation",
    "BimanualTracker",
    "Blob",
    "ContourMatch",
    "FilterConfig",
    "FingertipConfig",
    "FitResult",
    "HandObservation",
    "HandSizeConfig",
    "HandSizeEstimator",
    "HandTracker",
    "MatchConfig",
    "ModelFitConfig",
    "PalmConfig",
    "PalmEstimate",
    "PartialFit",
    "PointFilter",
    "SilhouetteFitter",
    "SkinConfig",
    "SkinModel",
    "StereoBlobTracker",
    "TipCandidates",
    "TrackerConfig",
    "TrackingConfig",
    "ViewData",
    "calibrate_profile",
    "check_hands",
    "check_image",
    "default_model_path",
    "detect_fingertips",
    "ellipse_from_moments",
    "estimate_palm",
    "extract_contour",
    "find_blobs",
    "fit_circles",
    "hysteresis",
    "k_curvature",
    "match_contours",
    "match_dtw",
    "match_icp",
    "order_five",
    "precision_recall",
    "resample_closed",
    "signed_area",
    "stereo_pairs",
]
