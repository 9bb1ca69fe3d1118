"""Per-feature statistics of a dataset, as LeRobot's ``meta/stats.json`` holds them.

Every feature gets ``min``, ``max``, ``mean``, ``std`` (population), ``count`` (rows, a
(1,) array) and the quantiles ``q01 q10 q50 q90 q99``. Vector features reduce over rows
(a (D,) array each); camera features reduce over every pixel of every frame, per channel
in RGB order, scaled to [0, 1], shaped (3, 1, 1).

Numeric stats are exact (numpy over the rows). Image stats come from a per-channel
histogram of the 256 byte values, so they are exact over every pixel and take bounded
memory however long the episode; an image quantile is the smallest byte value whose
cumulative share reaches the quantile.

Stats of several episodes combine as LeRobot combines them (`aggregate_stats`): counts
add, min/max of the parts, count-weighted mean, pooled variance; quantiles are the
count-weighted mean of the parts' quantiles (an approximation; exact for one part).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

QUANTILES: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
"""The quantiles every feature carries, as LeRobot's ``DEFAULT_QUANTILES``."""
QUANTILE_KEYS: tuple[str, ...] = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS: tuple[str, ...] = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)

Stats = dict[str, np.ndarray]
"""One feature's stats: `STAT_KEYS` -> arrays."""


def vector_stats(values: np.ndarray) -> Stats:
    """Stats of a numeric feature over its rows.

    Args:
        values: (N, D) or (N,) rows, N >= 1 (booleans count as 0/1).

    Returns:
        `STAT_KEYS` -> (D,) float64 arrays ((1,) for a scalar feature); ``count`` (1,).
    """
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(len(x), -1)  # (N, D)
    out: Stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)], dtype=np.int64),
    }
    quantiles = np.quantile(x, QUANTILES, axis=0)  # (5, D)
    for key, q in zip(QUANTILE_KEYS, quantiles, strict=True):
        out[key] = q
    return out


class ImageStats:
    """Accumulates per-channel byte histograms of RGB frames (bounded memory)."""

    def __init__(self) -> None:
        self.histogram = np.zeros((3, 256), dtype=np.int64)  # (channel, byte value)
        self.frames = 0

    def add(self, rgb: np.ndarray) -> None:
        """Count one (H, W, 3) uint8 RGB frame."""
        flat = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1, 3)
        for c in range(3):
            self.histogram[c] += np.bincount(flat[:, c], minlength=256)
        self.frames += 1

    def stats(self) -> Stats:
        """`STAT_KEYS` -> (3, 1, 1) arrays in [0, 1]; ``count`` is the frame count (1,)."""
        if self.frames == 0:
            raise ValueError("no frames counted")
        values = np.arange(256, dtype=np.float64) / 255.0
        h = self.histogram.astype(np.float64)  # (3, 256)
        n = h.sum(axis=1)  # (3,)
        mean = (h * values).sum(axis=1) / n
        var = (h * (values - mean[:, None]) ** 2).sum(axis=1) / n
        present = self.histogram > 0
        lo = np.array([values[np.flatnonzero(p)[0]] for p in present])
        hi = np.array([values[np.flatnonzero(p)[-1]] for p in present])
        cdf = np.cumsum(h, axis=1) / n[:, None]  # (3, 256)

        def shaped(v: np.ndarray) -> np.ndarray:
            return np.asarray(v, dtype=np.float64).reshape(3, 1, 1)

        out: Stats = {
            "min": shaped(lo),
            "max": shaped(hi),
            "mean": shaped(mean),
            "std": shaped(np.sqrt(var)),
            "count": np.array([self.frames], dtype=np.int64),
        }
        for key, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
            idx = np.array([np.searchsorted(cdf[c], q - 1e-12) for c in range(3)])
            out[key] = shaped(values[np.minimum(idx, 255)])
        return out


def aggregate_stats(parts: Sequence[Stats]) -> Stats:
    """Combine one feature's stats of several episodes (module docstring: how)."""
    if not parts:
        raise ValueError("no stats to aggregate")
    counts = np.array([float(p["count"][0]) for p in parts])  # (P,)
    total = counts.sum()
    means = np.stack([np.asarray(p["mean"], dtype=np.float64) for p in parts])  # (P, ...)
    w = counts.reshape(-1, *([1] * (means.ndim - 1))) / total
    mean = (means * w).sum(axis=0)
    variances = np.stack([np.asarray(p["std"], dtype=np.float64) ** 2 for p in parts])
    var = ((variances + (means - mean) ** 2) * w).sum(axis=0)
    out: Stats = {
        "min": np.min(np.stack([np.asarray(p["min"]) for p in parts]), axis=0),
        "max": np.max(np.stack([np.asarray(p["max"]) for p in parts]), axis=0),
        "mean": mean,
        "std": np.sqrt(np.maximum(var, 0.0)),
        "count": np.array([int(total)], dtype=np.int64),
    }
    for key in QUANTILE_KEYS:
        out[key] = (np.stack([np.asarray(p[key], dtype=np.float64) for p in parts]) * w).sum(axis=0)
    return out


def stats_to_json(stats: Mapping[str, Stats]) -> dict[str, dict[str, Any]]:
    """feature -> stat -> nested lists (``meta/stats.json``)."""
    return {
        feature: {key: np.asarray(value).tolist() for key, value in s.items()}
        for feature, s in stats.items()
    }


def stats_from_json(record: Mapping[str, Any]) -> dict[str, Stats]:
    """Inverse of `stats_to_json`."""
    return {
        feature: {
            key: np.asarray(value, dtype=np.int64 if key == "count" else np.float64)
            for key, value in s.items()
        }
        for feature, s in record.items()
    }


__all__ = [
    "QUANTILES",
    "QUANTILE_KEYS",
    "STAT_KEYS",
    "ImageStats",
    "Stats",
    "aggregate_stats",
    "stats_from_json",
    "stats_to_json",
    "vector_stats",
]
