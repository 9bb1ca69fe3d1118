"""`HandModelConfig`: the human hand model's settings as data (YAML at the edge).

``handbridge/data/human_hand.yaml`` (`DEFAULT_HAND_CONFIG_FILE`) ships the defaults;
`load_hand_config` reads such a file with ``yaml.safe_load`` into a validated, frozen
`HandModelConfig`, whose `build` makes the `HandModel`. Lengths in metres, angles in
degrees in the file (radians everywhere else).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from handbridge.errors import ConfigError, HandModelError, choices
from handbridge.hand import anthropometry
from handbridge.hand.joints import JOINT_NAMES, SIDES, Side
from handbridge.hand.model import HandModel
from handbridge.resources import data_path

_KEYS = ("side", "hand_length", "coupling", "joint_ranges_deg")

DEFAULT_HAND_CONFIG_FILE = data_path("human_hand.yaml")
"""The shipped hand model defaults (``handbridge/data/human_hand.yaml``, package data)."""


@dataclass(frozen=True)
class HandModelConfig:
    """Settings of a `HandModel` built from the Buchholz et al. (1992) proportions."""

    side: Side = "right"
    """``"right"`` or ``"left"``."""
    hand_length: float = anthropometry.DEFAULT_HAND_LENGTH
    """Wrist to the extended middle fingertip [m]."""
    coupling: float | tuple[float, ...] = 2.0 / 3.0
    """K of ``dip = K pip`` (thumb ``ip = K mcp``): one value or five."""
    joint_ranges_deg: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    """Joint name -> (lower, upper) [deg], overriding `anthropometry.JOINT_RANGES_DEG`; coupled
    joints follow K and are not read."""

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ConfigError(f"hand side must be one of {choices(SIDES)}, got {self.side!r}")
        lo, hi = anthropometry.HAND_LENGTH_RANGE
        if not (
            isinstance(self.hand_length, int | float)
            and not isinstance(self.hand_length, bool)
            and lo <= self.hand_length <= hi
        ):
            raise ConfigError(
                f"hand_length must be a length in [{lo}, {hi}] m, got {self.hand_length!r}"
            )
        ks = self.coupling if isinstance(self.coupling, tuple) else (self.coupling,)
        if len(ks) not in (1, 5) or not all(
            isinstance(k, int | float) and 0.0 <= k <= 1.0 for k in ks
        ):
            raise ConfigError(
                f"coupling must be one number or five (thumb..little) in [0, 1], got "
                f"{self.coupling!r}"
            )
        unknown = sorted(set(self.joint_ranges_deg) - set(JOINT_NAMES))
        if unknown:
            raise ConfigError(
                f"unknown joint(s) {unknown} in joint_ranges_deg; valid: {choices(JOINT_NAMES)}"
            )
        coupled = sorted(n for n in self.joint_ranges_deg if n.endswith("_dip") or n == "thumb_ip")
        if coupled:
            raise ConfigError(
                f"joint_ranges_deg lists coupled joint(s) {coupled}: their range is K times "
                "the range of the joint they follow; set that one instead"
            )
        for name, rng in self.joint_ranges_deg.items():
            if (
                len(rng) != 2
                or not all(isinstance(v, int | float) and math.isfinite(v) for v in rng)
                or not rng[0] < rng[1]
            ):
                raise ConfigError(f"range of {name} must be [lower, upper] in degrees, got {rng!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HandModelConfig:
        """A config from a parsed YAML mapping (unknown keys are an error)."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"a hand model config must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_KEYS))
        if unknown:
            raise ConfigError(
                f"unknown key(s) {unknown} in the hand model config; valid: {choices(_KEYS)}"
            )
        kwargs: dict[str, Any] = dict(data)
        if isinstance(kwargs.get("coupling"), list):
            kwargs["coupling"] = tuple(kwargs["coupling"])
        if "joint_ranges_deg" in kwargs:
            ranges = kwargs["joint_ranges_deg"] or {}
            if not isinstance(ranges, Mapping):
                raise ConfigError("joint_ranges_deg must map joint names to [lower, upper]")
            kwargs["joint_ranges_deg"] = {str(k): tuple(v) for k, v in ranges.items()}
        return cls(**kwargs)

    def build(self) -> HandModel:
        """The `HandModel` these settings describe."""
        ranges = {
            name: (math.radians(lo), math.radians(hi))
            for name, (lo, hi) in self.joint_ranges_deg.items()
        }
        try:
            return HandModel.default(
                side=self.side,
                hand_length=float(self.hand_length),
                coupling=self.coupling,
                joint_ranges=ranges,
            )
        except HandModelError as exc:
            raise ConfigError(f"hand model config does not build: {exc}") from None


def load_hand_config(path: str | Path) -> HandModelConfig:
    """Read a hand model YAML file (see `DEFAULT_HAND_CONFIG_FILE`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read hand model config {str(p)!r}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"hand model config {str(p)!r} is not valid YAML: {exc}") from None
    return HandModelConfig.from_dict(data or {})


__all__ = ["DEFAULT_HAND_CONFIG_FILE", "HandModelConfig", "load_hand_config"]
