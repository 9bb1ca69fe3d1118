"""Sensor effects applied to rendered frames, each optional and seeded.

- pixel noise: additive zero-mean Gaussian noise, ``noise_sigma`` grey levels (quantised
  to whole levels and drawn through a 256-entry quantile table, so it costs one
  uniform byte per channel);
- motion blur: the image is the mean of ``motion_blur_samples`` renders spread evenly
  over the exposure (exact temporal integration of the scene; ground truth is at
  mid-exposure);
- illumination drift: a global gain ``1 + drift * sin(...)`` shared by both cameras, and
  white-balance drift, per-camera per-channel gains ``1 + white_balance_drift * sin(...)``,
  both smooth over ``drift_period`` seconds with seeded phases;
- dropped frames: each stereo pair is lost with probability ``drop_rate`` (the source
  skips its index);
- camera time offset: the right camera captures ``time_offset`` seconds after the left
  one; it is rendered at its own capture time, so its image and truth are exact.

Units: seconds, grey levels (0-255), fractions.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from handbridge.errors import ConfigError

MAX_NOISE_SIGMA = 40.0
"""Largest noise standard deviation [grey levels] (the table's tails fit in a byte)."""


@dataclass(frozen=True)
class SensorEffects:
    """Which sensor effects to simulate (all off by default)."""

    noise_sigma: float = 0.0
    """Standard deviation of additive pixel noise [grey levels], 0 = off."""
    motion_blur_samples: int = 0
    """Renders averaged over the exposure; 0 or 1 = off."""
    exposure: float = 1.0 / 60.0
    """Exposure time for motion blur [s]."""
    drift: float = 0.0
    """Amplitude of the global illumination gain drift (0.2 = +-20 %)."""
    white_balance_drift: float = 0.0
    """Amplitude of the per-channel gain drift per camera."""
    drift_period: float = 8.0
    """Period of the drifts [s]."""
    drop_rate: float = 0.0
    """Probability that a stereo pair is dropped, in [0, 1)."""
    time_offset: float = 0.0
    """Right capture time minus left capture time [s]."""

    def __post_init__(self) -> None:
        checks = (
            (
                "noise_sigma",
                0.0 <= self.noise_sigma <= MAX_NOISE_SIGMA,
                f"in [0, {MAX_NOISE_SIGMA}]",
            ),
            ("motion_blur_samples", 0 <= self.motion_blur_samples <= 64, "in [0, 64]"),
            ("exposure", self.exposure > 0.0, "> 0"),
            ("drift", 0.0 <= self.drift < 1.0, "in [0, 1)"),
            ("white_balance_drift", 0.0 <= self.white_balance_drift < 1.0, "in [0, 1)"),
            ("drift_period", self.drift_period > 0.0, "> 0"),
            ("drop_rate", 0.0 <= self.drop_rate < 1.0, "in [0, 1)"),
            ("time_offset", abs(self.time_offset) <= 1.0, "within +-1 s"),
        )
        for name, ok, want in checks:
            value = getattr(self, name)
            if not ok or not np.isfinite(value):
                raise ConfigError(f"SensorEffects.{name} = {value!r}; want {want}")

    @property
    def blurred(self) -> bool:
        """Whether motion blur is on."""
        return self.motion_blur_samples > 1

    def exposure_offsets(self) -> np.ndarray:
        """(S,) sub-frame times relative to mid-exposure [s] (one zero when blur is off)."""
        if not self.blurred:
            return np.zeros(1)
        s = self.motion_blur_samples
        return (np.arange(s) + 0.5) / s * self.exposure - self.exposure / 2


class EffectsState:
    """The seeded random part of the effects for one sequence (phases, noise stream).

    Args:
        effects: what to simulate.
        rng: the generator (its stream is consumed by phases, drops and noise).
    """

    def __init__(self, effects: SensorEffects, rng: np.random.Generator) -> None:
        self.effects = effects
        self._rng = rng
        self._phase_gain = float(rng.uniform(0, 2 * np.pi))
        self._phase_wb = rng.uniform(0, 2 * np.pi, size=(2, 3))
        sigma = effects.noise_sigma
        self._noise_luts: tuple[np.ndarray, np.ndarray] | None = None
        if sigma > 0:
            nd = NormalDist()
            z = np.array([nd.inv_cdf((i + 0.5) / 256.0) for i in range(256)])
            levels = np.rint(sigma * z)
            self._noise_luts = (
                np.clip(levels, 0, 255).astype(np.uint8),
                np.clip(-levels, 0, 255).astype(np.uint8),
            )

    def dropped(self, n: int) -> np.ndarray:
        """(n,) bool: which of n stereo pairs are dropped."""
        if self.effects.drop_rate <= 0:
            return np.zeros(n, dtype=bool)
        return np.asarray(self._rng.random(n) < self.effects.drop_rate)

    def gains(self, t: float, cam: int) -> np.ndarray:
        """(3,) multiplicative BGR gains of camera ``cam`` at time ``t`` [s]."""
        e = self.effects
        w = 2 * np.pi / e.drift_period
        g = 1.0 + e.drift * np.sin(w * t + self._phase_gain)
        wb = 1.0 + e.white_balance_drift * np.sin(w * t + self._phase_wb[cam])
        return np.asarray(g * wb)

    def apply(self, image: np.ndarray, t: float, cam: int) -> np.ndarray:
        """Illumination/white-balance drift then noise on a (H, W, 3) uint8 BGR image."""
        import cv2

        e = self.effects
        out = image
        if e.drift > 0 or e.white_balance_drift > 0:
            levels = np.arange(256, dtype=np.float64)[:, None] * self.gains(t, cam)[None, :]
            lut = np.clip(np.rint(levels), 0, 255).astype(np.uint8).reshape(1, 256, 3)
            out = cv2.LUT(out, lut)
        if self._noise_luts is not None:
            u = self._rng.integers(0, 256, size=out.shape, dtype=np.uint8)
            pos = cv2.LUT(u, self._noise_luts[0])
            neg = cv2.LUT(u, self._noise_luts[1])
            out = cv2.subtract(cv2.add(out, pos), neg)
        return np.asarray(out)


def average_images(images: list[np.ndarray]) -> np.ndarray:
    """The rounded mean of equally shaped uint8 images (the motion-blurred exposure)."""
    if len(images) == 1:
        return images[0]
    acc = np.zeros(images[0].shape, dtype=np.uint16)
    for img in images:
        acc += img
    n = len(images)
    return np.asarray((acc + n // 2) // n, dtype=np.uint8)


__all__ = ["MAX_NOISE_SIGMA", "EffectsState", "SensorEffects", "average_images"]
