"""`HandProfile`: one user's hand shape (size, finger proportions, side) as data.

The anthropometric model (`handbridge.hand.anthropometry`) scales every length from one
number, the hand length. A profile says how a particular hand departs from it: its
hand length and, per finger, a factor on the finger's link lengths relative to the
Buchholz et al. (1992) proportions (1.0: as the table says). `HandProfile.model` builds
the `HandModel`; `load_profile` / `save_profile` read and write the YAML file that
``handbridge hand calibrate`` measures and ``--hand-profile`` reads::

    # handbridge hand profile
    version: 1
    side: right
    hand_length: 0.176         # wrist to the tip of the extended middle finger [m]
    finger_scales:             # link lengths / the anthropometric ones, per finger
      thumb: 1.0
      index: 1.0
      middle: 1.0
      ring: 1.0
      little: 1.0
    spread: 0.0012             # [m] spread of the measurement (0: unknown)
    frames: 58                 # frames the measurement used (0: not measured)

Units: metres.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from handbridge.errors import HandModelError, HandProfileError, choices
from handbridge.hand import anthropometry
from handbridge.hand.joints import FINGERS, SIDES, Side
from handbridge.hand.model import HandModel

PROFILE_VERSION: Final = 1
"""Version of the profile file format written by `save_profile`."""

HAND_LENGTH_RANGE: Final = (0.10, 0.30)
"""Plausible hand lengths [m] (adult hands span about 0.16-0.22 m; children smaller)."""

FINGER_SCALE_RANGE: Final = (0.7, 1.3)
"""Plausible per-finger factors on the anthropometric link lengths."""

_KEYS: Final = ("version", "side", "hand_length", "finger_scales", "spread", "frames")


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class HandProfile:
    """One user's hand shape.

    Attributes:
        side: ``"right"`` or ``"left"``.
        hand_length: wrist to the tip of the extended middle finger [m], in
            `HAND_LENGTH_RANGE`.
        finger_scales: (5,) factors (thumb..little) on each finger's three link lengths
            relative to the anthropometric ones of a hand of ``hand_length``, each in
            `FINGER_SCALE_RANGE`; the palm (finger bases) follows ``hand_length`` alone.
        spread: [m] spread (median absolute deviation) of the per-frame measurements the
            hand length came from; 0 when not measured.
        frames: frames the measurement used; 0 when not measured.
    """

    side: Side = "right"
    hand_length: float = anthropometry.DEFAULT_HAND_LENGTH
    finger_scales: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 1.0)
    spread: float = 0.0
    frames: int = 0

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise HandProfileError(f"side must be one of {choices(SIDES)}, got {self.side!r}")
        lo, hi = HAND_LENGTH_RANGE
        if not (_number(self.hand_length) and lo <= self.hand_length <= hi):
            raise HandProfileError(
                f"hand_length must be a length in [{lo}, {hi}] m, got {self.hand_length!r}"
            )
        scales = tuple(self.finger_scales)
        if len(scales) != 5 or not all(_number(s) for s in scales):
            raise HandProfileError(
                f"finger_scales must be five numbers ({', '.join(FINGERS)}), got "
                f"{self.finger_scales!r}"
            )
        slo, shi = FINGER_SCALE_RANGE
        for f, s in zip(FINGERS, scales, strict=True):
            if not slo <= s <= shi:
                raise HandProfileError(
                    f"finger scale of the {f} must lie in [{slo}, {shi}], got {s!r}"
                )
        if not (_number(self.spread) and self.spread >= 0.0):
            raise HandProfileError(f"spread must be a length >= 0 [m], got {self.spread!r}")
        if isinstance(self.frames, bool) or not isinstance(self.frames, int) or self.frames < 0:
            raise HandProfileError(f"frames must be an integer >= 0, got {self.frames!r}")
        object.__setattr__(self, "hand_length", float(self.hand_length))
        object.__setattr__(self, "finger_scales", tuple(float(s) for s in scales))
        object.__setattr__(self, "spread", float(self.spread))

    def model(
        self,
        coupling: float | tuple[float, ...] = 2.0 / 3.0,
        joint_ranges: Mapping[str, tuple[float, float]] | None = None,
    ) -> HandModel:
        """The `HandModel` of this hand.

        Args:
            coupling: K of ``dip = K pip`` (thumb ``ip = K mcp``), one value or five.
            joint_ranges: optional overrides, joint name -> (lower, upper) [rad].
        """
        length = self.hand_length
        links = anthropometry.segment_lengths(length) * np.asarray(self.finger_scales)[:, None]
        try:
            return HandModel.build(
                side=self.side,
                link_lengths=links,
                base_positions=anthropometry.base_positions(length),
                coupling=coupling,
                joint_ranges=joint_ranges,
                hand_length=length,
            )
        except HandModelError as exc:
            raise HandProfileError(f"hand profile does not build a hand model: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """The profile as plain YAML/JSON data (the file's mapping)."""
        return {
            "version": PROFILE_VERSION,
            "side": self.side,
            "hand_length": self.hand_length,
            "finger_scales": dict(zip(FINGERS, self.finger_scales, strict=True)),
            "spread": self.spread,
            "frames": int(self.frames),
        }

    @classmethod
    def from_dict(cls, data: object, what: str = "hand profile") -> HandProfile:
        """A profile from a parsed YAML mapping (unknown keys are an error)."""
        if not isinstance(data, Mapping):
            raise HandProfileError(f"{what} must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(map(str, data)) - set(_KEYS))
        if unknown:
            raise HandProfileError(f"unknown key(s) {unknown} in {what}; valid: {choices(_KEYS)}")
        version = data.get("version", PROFILE_VERSION)
        if version != PROFILE_VERSION:
            raise HandProfileError(
                f"{what} has version {version!r}; this handbridge reads version {PROFILE_VERSION}"
            )
        if "hand_length" not in data:
            raise HandProfileError(f"{what} has no hand_length [m]")
        kwargs: dict[str, Any] = {k: data[k] for k in ("side", "hand_length", "spread", "frames")
                                  if k in data}  # fmt: skip
        scales = data.get("finger_scales")
        if scales is not None:
            if not isinstance(scales, Mapping):
                raise HandProfileError(
                    f"finger_scales in {what} must map fingers ({', '.join(FINGERS)}) to "
                    f"factors, got {scales!r}"
                )
            bad = sorted(set(map(str, scales)) - set(FINGERS))
            if bad:
                raise HandProfileError(
                    f"unknown finger(s) {bad} in finger_scales of {what}; valid: {choices(FINGERS)}"
                )
            kwargs["finger_scales"] = tuple(scales.get(f, 1.0) for f in FINGERS)
        try:
            return cls(**kwargs)
        except HandProfileError as exc:
            raise HandProfileError(f"{what}: {exc}") from None


def load_profile(path: str | Path) -> HandProfile:
    """Read a hand profile YAML file (see the module docstring).

    Raises:
        HandProfileError: the file cannot be read, is not YAML, or holds bad values.
    """
    p = Path(path)
    what = f"hand profile {str(p)!r}"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise HandProfileError(f"cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise HandProfileError(f"{what} is not a text (UTF-8) file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise HandProfileError(f"{what} is not valid YAML: {exc}") from None
    return HandProfile.from_dict(data, what)


def save_profile(profile: HandProfile, path: str | Path) -> Path:
    """Write ``profile`` as YAML to ``path`` (parent folders made); returns the path."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        text = "# handbridge hand profile (handbridge hand calibrate); lengths in metres\n"
        text += yaml.safe_dump(profile.to_dict(), sort_keys=False)
        p.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise HandProfileError(f"cannot write hand profile {str(p)!r}: {exc.strerror}") from None
    return p


__all__ = [
    "FINGER_SCALE_RANGE",
    "HAND_LENGTH_RANGE",
    "PROFILE_VERSION",
    "HandProfile",
    "load_profile",
    "save_profile",
]
