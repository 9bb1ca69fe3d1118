"""The one error root of handbridge and its stage-specific subclasses.

Every error a user can cause (bad file, bad name, bad array) is a `HandbridgeError`
whose message names the bad value and, where there is a finite set, the valid choices.
Losing the hand is a state (a `HandObservation` with no hand), never an exception.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence


class HandbridgeError(Exception):
    """Root of every error raised on purpose by handbridge."""


class ConfigError(HandbridgeError, ValueError):
    """A configuration value or a command-line option is invalid."""


class CalibrationError(HandbridgeError, ValueError):
    """A stereo rig or camera calibration file or value is invalid."""


class HandModelError(HandbridgeError, ValueError):
    """A human hand model, pose or keypoint array is invalid."""


class HandProfileError(HandModelError):
    """A user's hand profile file or value is invalid (size, proportions, side)."""


class RenderError(HandbridgeError):
    """The synthetic renderer cannot do what was asked (bad sequence, no output dir...)."""


class GLBackendError(RenderError):
    """No offscreen OpenGL backend works on this machine."""


class VisionError(HandbridgeError, ValueError):
    """An image or tracker input is invalid (wrong size, type, channels)."""


class RobotModelError(HandbridgeError):
    """A robot hand model cannot be found, loaded or compiled."""


class RetargetConfigError(HandbridgeError, ValueError):
    """A retargeting config names something the robot does not have, or is malformed."""


class SimulationError(HandbridgeError):
    """The simulation cannot be built or stepped."""


class SourceError(HandbridgeError):
    """A frame source (camera, video, folder, recording) cannot be opened or read."""


class RecordingError(HandbridgeError):
    """A capture file cannot be written or read back."""


class BridgeError(HandbridgeError):
    """The network bridge cannot start, or a message is invalid."""


def choices(valid: Iterable[object]) -> str:
    """Format a set of valid values for an error message: ``'a', 'b', 'c'``."""
    return ", ".join(repr(v) for v in sorted(valid, key=str))


def check_fractions(config: object, names: Iterable[str], what: str = "") -> None:
    """Refuse a field of ``config`` among ``names`` outside [0, 1].

    Raises:
        ConfigError: naming the field (after ``what``, e.g. ``"skin "``) and its value.
    """
    for name in names:
        value = getattr(config, name)
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"{what}{name} must be in [0, 1], got {value!r}")


def check_at_least(value: float, low: float, name: str, unit: str = "") -> None:
    """Refuse ``value`` below ``low`` (or not a number).

    Raises:
        ConfigError: "``name`` must be >= ``low`` ``unit``, got ``value``".
    """
    if not value >= low:
        bound = f"{low} {unit}" if unit else f"{low}"
        raise ConfigError(f"{name} must be >= {bound}, got {value!r}")


def check_positive(config: object, names: Iterable[str], what: str = "") -> None:
    """Refuse a field of ``config`` among ``names`` that is not finite and > 0.

    Raises:
        ConfigError: naming the field (after ``what``, e.g. ``"safety "``) and its value.
    """
    for name in names:
        value = getattr(config, name)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{what}{name} must be > 0, got {value!r}")


def index_of(
    value: str, valid: Sequence[str], error: type[HandbridgeError], noun: str, where: str
) -> int:
    """Where ``value`` stands in ``valid``.

    Raises:
        error: "``noun`` ``value`` is not in ``where``", with the valid values.
    """
    try:
        return valid.index(value)
    except ValueError:
        raise error(f"{noun} {value!r} is not in {where}; valid: {choices(valid)}") from None


__all__ = [
    "BridgeError",
    "CalibrationError",
    "ConfigError",
    "GLBackendError",
    "HandModelError",
    "HandProfileError",
    "HandbridgeError",
    "RecordingError",
    "RenderError",
    "RetargetConfigError",
    "RobotModelError",
    "SimulationError",
    "SourceError",
    "VisionError",
    "check_at_least",
    "check_fractions",
    "check_positive",
    "choices",
    "index_of",
]
