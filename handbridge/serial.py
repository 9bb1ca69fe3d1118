"""Lossless conversion of numpy arrays to JSON-able records and back.

The value types that cross stage boundaries (`StereoFrame` metadata, `HandObservation`,
`HandPose`, `RobotCommand`, `SimState`) serialise through these helpers, so a recording
replays bit-exactly: an array becomes ``{"dtype", "shape", "b64"}`` with its raw
little-endian bytes in base64.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandbridgeError, RecordingError

_DTYPES = ("bool", "uint8", "uint16", "int32", "int64", "float32", "float64")
MAX_NDIM = 8
"""Most dimensions an array record may have."""
MAX_ELEMENTS = 1 << 31
"""Most values an array record may hold (a shape like ``[2**70]`` is refused)."""


def array_to_record(array: ArrayLike) -> dict[str, Any]:
    """An array as a JSON-able dict that `array_from_record` turns back bit-exactly."""
    a = np.asarray(array)
    if a.dtype.name not in _DTYPES:
        raise RecordingError(f"cannot record dtype {a.dtype.name!r}; valid: {', '.join(_DTYPES)}")
    # astype keeps 0-d arrays 0-d (np.ascontiguousarray would make them (1,)).
    a = a.astype(a.dtype.newbyteorder("<"), order="C", copy=False)
    return {
        "dtype": a.dtype.name,
        "shape": list(a.shape),
        "b64": base64.b64encode(a.tobytes()).decode("ascii"),
    }


def array_from_record(record: Any) -> np.ndarray:
    """The array stored by `array_to_record`; validates the record first.

    Raises:
        RecordingError: when the record is not a well-formed array record.
    """
    if not isinstance(record, dict) or set(record) != {"dtype", "shape", "b64"}:
        raise RecordingError(f"not an array record (want keys dtype, shape, b64): {record!r:.80}")
    dtype, shape, b64 = record["dtype"], record["shape"], record["b64"]
    if dtype not in _DTYPES:
        raise RecordingError(f"array record has dtype {dtype!r}; valid: {', '.join(_DTYPES)}")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(
            isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= MAX_ELEMENTS for n in shape
        )
    ):
        raise RecordingError(f"array record has a bad shape {shape!r:.80}")
    if math.prod(shape) > MAX_ELEMENTS:  # exact Python ints: no int64 overflow
        raise RecordingError(f"array record of shape {shape} holds more than {MAX_ELEMENTS} values")
    if not isinstance(b64, str):
        raise RecordingError(f"array record has b64 of type {type(b64).__name__}, want a string")
    try:
        raw = base64.b64decode(b64, validate=True)
    except (ValueError, TypeError) as exc:
        raise RecordingError(f"array record has bad base64 data: {exc}") from None
    dt = np.dtype(dtype).newbyteorder("<")
    count = math.prod(shape)
    if len(raw) != count * dt.itemsize:
        raise RecordingError(
            f"array record holds {len(raw)} bytes, shape {shape} of {dtype} needs "
            f"{count * dt.itemsize}"
        )
    return np.frombuffer(raw, dtype=dt).astype(np.dtype(dtype)).reshape(shape)


def record_decoder(
    spec: tuple[str, str], what: str, error: type[HandbridgeError]
) -> Callable[[Any], Any]:
    """The ``from_record`` of the value type ``spec`` (module, class name), imported now.

    Raises:
        error: the type is not installed (``cannot decode <what>``, naming the type).
    """
    import importlib

    module_name, class_name = spec
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError):
        raise error(f"cannot decode {what}: {module_name}.{class_name} is not available") from None
    decoder: Callable[[Any], Any] = cls.from_record
    return decoder


@contextmanager
def reading_record(
    what: str, errors: tuple[type[Exception], ...] = (KeyError, TypeError, IndexError)
) -> Iterator[None]:
    """Around the reading of one ``what`` record (a value type's ``from_record``): a key
    it lacks or a value of the wrong kind (one of ``errors``) raises `RecordingError`
    ``bad <what> record: <the fault>``, so a malformed recording never ends in a traceback.
    """
    try:
        yield
    except errors as exc:
        raise RecordingError(f"bad {what} record: {exc!r}") from None


__all__ = ["array_from_record", "array_to_record", "reading_record", "record_decoder"]
