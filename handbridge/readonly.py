"""Read-only arrays: how the immutable values (`HandPose`, `HandObservation`, ...) hold data.

A frozen dataclass does not stop writes into the numpy arrays it holds; these helpers
turn the write flag off, so a consumer that tries to change a value it was handed gets
``ValueError: assignment destination is read-only`` instead of corrupting it silently.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandbridgeError


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` itself, made read-only (no copy: only for arrays the caller owns)."""
    a.setflags(write=False)
    return a


def frozen_array(
    a: ArrayLike,
    shape: tuple[int, ...] | None,
    what: str,
    error: type[HandbridgeError] = HandbridgeError,
) -> np.ndarray:
    """A read-only float64 copy of ``a``, or ``error`` when its shape is not ``shape``.

    Args:
        a: the values.
        shape: the shape it must have; None: any.
        what: the value's name for the message (``"SimState.qpos"``).
        error: the `HandbridgeError` subclass to raise.
    """
    arr = np.array(a, dtype=np.float64)
    if shape is not None and arr.shape != shape:
        raise error(f"{what} must have shape {shape}, got {arr.shape}")
    return readonly(arr)


__all__ = ["frozen_array", "readonly"]
