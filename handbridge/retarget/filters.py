"""Jitter filters for retargeting targets: exponential low-pass and the One Euro filter.

Both filter whole arrays element-wise (vectorised) and keep their state between calls;
`reset` forgets it. The One Euro filter (Casiez, Roussel & Vogel, CHI 2012) adapts its
cutoff to the speed: ``fc = min_cutoff + beta * |dx/dt|``, so slow motion is smoothed hard
(little jitter) and fast motion lags little. Times in [s], frequencies in [Hz]; ``beta``
in [s/unit] of the filtered quantity.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError
from handbridge.retarget.settings import FilterSettings


class Filter(Protocol):
    """A stateful array filter."""

    def __call__(self, x: ArrayLike, t: float) -> np.ndarray:
        """Filter sample ``x`` taken at time ``t`` [s]."""
        ...

    def reset(self) -> None:
        """Forget the state."""
        ...


class IdentityFilter:
    """No filtering."""

    def __call__(self, x: ArrayLike, t: float) -> np.ndarray:
        return np.array(x, dtype=float)

    def reset(self) -> None:
        return None


class LowPassFilter:
    """Exponential smoothing ``y = alpha * x + (1 - alpha) * y_prev``; alpha in (0, 1]."""

    def __init__(self, alpha: float) -> None:
        if not 0 < alpha <= 1:
            raise ConfigError(f"low-pass alpha must be in (0, 1], got {alpha!r}")
        self.alpha = float(alpha)
        self._y: np.ndarray | None = None

    def __call__(self, x: ArrayLike, t: float) -> np.ndarray:
        xa = np.array(x, dtype=float)
        if self._y is None or self._y.shape != xa.shape:
            self._y = xa
        else:
            self._y = self.alpha * xa + (1.0 - self.alpha) * self._y
        return self._y.copy()

    def reset(self) -> None:
        self._y = None


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff))
    return 1.0 / (1.0 + tau / dt)


class OneEuroFilter:
    """One Euro filter on arrays; each element is filtered independently.

    Args:
        min_cutoff: [Hz] cutoff at rest (lower: less jitter, more lag).
        beta: Speed coefficient (higher: less lag on fast motion).
        d_cutoff: [Hz] cutoff of the derivative estimate.
    """

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.0, d_cutoff: float = 1.0) -> None:
        if min_cutoff <= 0 or d_cutoff <= 0 or beta < 0:
            raise ConfigError(
                f"One Euro needs min_cutoff > 0, d_cutoff > 0, beta >= 0; got "
                f"{min_cutoff}, {d_cutoff}, {beta}"
            )
        self.min_cutoff = float(min_cutoff)
        self.beta = float(beta)
        self.d_cutoff = float(d_cutoff)
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t: float | None = None

    def __call__(self, x: ArrayLike, t: float) -> np.ndarray:
        xa = np.array(x, dtype=float)
        if self._x is None or self._t is None or self._x.shape != xa.shape:
            self._x, self._dx, self._t = xa, np.zeros_like(xa), float(t)
            return xa.copy()
        dt = float(t) - self._t
        if dt <= 0:  # repeated or out-of-order timestamp: keep the state
            return self._x.copy()
        dx_prev = self._dx if self._dx is not None else np.zeros_like(xa)
        dx = (xa - self._x) / dt
        a_d = _alpha(self.d_cutoff, dt)
        self._dx = a_d * dx + (1 - a_d) * dx_prev
        cutoff = self.min_cutoff + self.beta * np.abs(self._dx)
        a = _alpha(cutoff, dt)
        self._x = a * xa + (1 - a) * self._x
        self._t = float(t)
        return self._x.copy()

    def reset(self) -> None:
        self._x = self._dx = None
        self._t = None


def make_filter(settings: FilterSettings) -> Filter:
    """The filter a config asks for."""
    if settings.kind == "lowpass":
        return LowPassFilter(settings.alpha)
    if settings.kind == "one_euro":
        return OneEuroFilter(settings.min_cutoff, settings.beta, settings.d_cutoff)
    return IdentityFilter()


__all__ = ["Filter", "IdentityFilter", "LowPassFilter", "OneEuroFilter", "make_filter"]
