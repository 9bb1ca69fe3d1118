"""`make_detector`: the detector a `--detector` option names, or None for the contour
tracker alone."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Final, Literal, get_args

from handbridge.errors import ConfigError, choices
from handbridge.vision.detector.base import CheckedDetector
from handbridge.vision.detector.models import DetectorUnavailable

if TYPE_CHECKING:
    from handbridge.vision.detector.mediapipe import MediaPipeConfig

log = logging.getLogger(__name__)

DetectorName = Literal["auto", "mediapipe", "none"]
DETECTORS: Final[tuple[str, ...]] = get_args(DetectorName)
"""Valid `make_detector` names: ``auto`` (MediaPipe when installed, else none),
``mediapipe`` (required: an error when it is not installed), ``none``."""


class UnknownDetector(ConfigError):
    """A detector name that is not one of `DETECTORS`."""


def check_detector_name(name: str) -> DetectorName:
    """``name`` if it is a valid detector name.

    Raises:
        UnknownDetector: naming the valid options.
    """
    if name not in DETECTORS:
        raise UnknownDetector(f"unknown detector {name!r}; valid: {choices(DETECTORS)}")
    return name  # type: ignore[return-value]


def make_detector(
    name: str = "auto", config: MediaPipeConfig | None = None
) -> CheckedDetector | None:
    """The keypoint detector called ``name``, wrapped so that its output is sanitised.

    Args:
        name: one of `DETECTORS`.
        config: the MediaPipe backend's settings (default `MediaPipeConfig()`).

    Returns:
        The detector, or None for ``"none"`` and for ``"auto"`` when MediaPipe is not
        installed (logged with the install command: the contour tracker runs alone).

    Raises:
        UnknownDetector: for a name not in `DETECTORS`.
        DetectorUnavailable: for ``"mediapipe"`` when it is not installed (says how).
    """
    which = check_detector_name(name)
    if which == "none":
        return None
    from handbridge.vision.detector.mediapipe import MediaPipeDetector

    try:
        return CheckedDetector(MediaPipeDetector(config))
    except DetectorUnavailable as exc:
        if which == "mediapipe":
            raise
        log.warning("keypoint detector off (contour tracker alone): %s", exc)
        return None
