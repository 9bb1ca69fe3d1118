"""Plausibility of human hand keypoints before any IK or retargeting: units, degenerate
frames, handedness.

Keypoints are (N, 21, 3) [m] in MediaPipe order. The checks use only the keypoints' own
geometry (no frame convention), so they hold in any reference frame:

- **Units**: the length of the middle finger's chain (wrist -> MCP -> PIP -> DIP -> tip,
  pose-independent) must lie in `HAND_LENGTH_RANGE` [m] (median over frames); a hand of
  150 "metres" is named as millimetres, one of 15 as centimetres.
- **Glitches**: a frame whose hand is more than `MAX_LENGTH_RATIO` longer or shorter than
  the median is not usable.
- **Degenerate frames**: a frame whose palm triangle (wrist, index MCP, little MCP) has
  almost no area (all points equal, collinear) cannot give a palm frame; such frames,
  like frames with a NaN, are not usable.
- **Handedness**: the palm's side is where the fingers flex and the thumb opposes. In the
  palm frame (z wrist -> middle MCP, y little MCP -> index MCP, x = y x z) a right hand's
  finger joints lie at mean x > 0 and a left hand's at x < 0 (the mirror), by about a
  quarter of the hand length in a natural pose; a flat hand says nothing (|score| below
  `HANDEDNESS_MIN`).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from handbridge.errors import HandModelError
from handbridge.hand.anthropometry import HAND_LENGTH_RANGE

MIN_PALM_AREA = 0.02
"""Smallest palm triangle area, as a fraction of the squared hand length."""
MAX_LENGTH_RATIO = 1.5
"""Frames whose hand length differs from the median by more than this factor are not used."""
HANDEDNESS_MIN = 0.08
"""Smallest |median handedness score| (a fraction of the hand length) that decides."""
_MIDDLE_CHAIN = (0, 9, 10, 11, 12)
_FLEXING = (2, 3, 4, 6, 7, 8, 10, 11, 12, 14, 15, 16, 18, 19, 20)


class KeypointCheck(NamedTuple):
    """What `check_hand_keypoints` found."""

    usable: np.ndarray
    """(N,) bool: finite and not degenerate."""
    hand_length: float
    """Median middle-finger chain length of the usable frames [m]."""
    handedness: str | None
    """"right", "left", or None where the data do not tell (a flat hand)."""
    handedness_score: float
    """Median score (> 0 right, < 0 left), a fraction of the hand length."""
    side_mismatch: bool
    """The keypoints' handedness contradicts the side asked for."""


def _unit_guess(length: float) -> str:
    for scale, unit in ((1e3, "millimetres"), (1e2, "centimetres"), (1e6, "micrometres")):
        lo, hi = HAND_LENGTH_RANGE
        if lo * scale <= length <= hi * scale:
            return f"; the keypoints look like {unit}: divide them by {scale:g}"
    return ""


def handedness_scores(keypoints: np.ndarray) -> np.ndarray:
    """(N,) handedness score of each frame (> 0 right, < 0 left), see the module docstring."""
    kp = np.asarray(keypoints, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        wrist = kp[:, 0]
        z = kp[:, 9] - wrist
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        y = kp[:, 5] - kp[:, 17]
        y -= np.sum(y * z, axis=1, keepdims=True) * z
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        x = np.cross(y, z)
        length = chain_lengths(kp)
        offsets = np.sum((kp[:, list(_FLEXING)] - wrist[:, None]) * x[:, None], axis=-1)
        result: np.ndarray = offsets.mean(axis=1) / length
    return result


def chain_lengths(keypoints: np.ndarray) -> np.ndarray:
    """(N,) middle-finger chain length wrist -> tip of each frame [m]."""
    chain = keypoints[:, list(_MIDDLE_CHAIN)]
    lengths: np.ndarray = np.linalg.norm(np.diff(chain, axis=1), axis=-1).sum(axis=1)
    return lengths


def check_hand_keypoints(
    keypoints: np.ndarray, what: str = "keypoints", side: str | None = None
) -> KeypointCheck:
    """Check (N, 21, 3) keypoints [m]; refuse what no IK can make sense of.

    Args:
        keypoints: (N, 21, 3) float64 [m] (NaN marks a missing frame).
        what: what they are, for messages (the file name).
        side: the side the caller will treat them as; a contradiction is warned about
            and flagged (`KeypointCheck.side_mismatch`), not refused.

    Raises:
        HandModelError: no usable frame (all NaN, all degenerate), or a hand length
            outside `HAND_LENGTH_RANGE` (wrong units).
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    finite = np.all(np.isfinite(kp), axis=(1, 2))
    if not np.any(finite):
        raise HandModelError(f"{what}: no frame has finite keypoints (all {len(kp)} hold NaN/inf)")
    lengths = np.full(len(kp), np.nan)
    lengths[finite] = chain_lengths(kp[finite])
    a, b, c = kp[:, 0], kp[:, 5], kp[:, 17]
    with np.errstate(invalid="ignore"):
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        degenerate = ~(area > MIN_PALM_AREA * lengths**2) | ~(lengths > 0)
    usable = finite & ~degenerate
    if not np.any(usable):
        raise HandModelError(
            f"{what}: every finite frame is degenerate (the wrist, index and little-finger "
            "MCPs coincide or lie on a line); these are not hand keypoints"
        )
    length = float(np.median(lengths[usable]))
    # A frame whose hand is far longer or shorter than the others' is a glitch, not a hand.
    with np.errstate(invalid="ignore"):
        usable &= np.abs(np.log(lengths / length)) <= np.log(MAX_LENGTH_RATIO)
    lo, hi = HAND_LENGTH_RANGE
    if not lo <= length <= hi:
        raise HandModelError(
            f"{what}: the hand is {length:.4g} m long (wrist to middle tip along the finger; "
            f"a hand is {lo}-{hi} m){_unit_guess(length)}"
        )
    score = float(np.median(handedness_scores(kp[usable])))
    handedness = None
    if abs(score) >= HANDEDNESS_MIN:
        handedness = "right" if score > 0 else "left"
    mismatch = side is not None and handedness is not None and handedness != side
    if mismatch:
        warnings.warn(
            f"{what}: the keypoints look like a {handedness} hand (score {score:+.2f}) but "
            f"side {side!r} was asked for; the result will be mirrored wrong (give "
            f"--side {handedness})",
            stacklevel=2,
        )
    return KeypointCheck(usable, length, handedness, score, bool(mismatch))


__all__ = [
    "HANDEDNESS_MIN",
    "HAND_LENGTH_RANGE",
    "MAX_LENGTH_RATIO",
    "MIN_PALM_AREA",
    "KeypointCheck",
    "chain_lengths",
    "check_hand_keypoints",
    "handedness_scores",
]
