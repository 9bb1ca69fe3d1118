"""One validated loader for every array a user hands in (``.npy`` / ``.npz`` files).

Everything is checked before any work is done, and every refusal is a `ConfigError`
naming the file, the bad value and what is wanted: the file exists and is a NumPy file
of the kind its suffix says (an ``.npz`` given where an ``.npy`` is wanted, or the
reverse, is named as such), no pickled objects, a real numeric dtype (no complex, no
structured, no object, no strings), the wanted shape, at least one row. Finiteness is
the caller's to judge (NaN may mark a missing frame), so `finite_rows` says which rows
hold only finite values.
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError

NPY_MAGIC = b"\x93NUMPY"
"""The first bytes of an ``.npy`` file."""
ZIP_MAGIC = b"PK\x03\x04"
"""The first bytes of an ``.npz`` (zip) file."""
MAX_FILE_BYTES = 4 << 30
"""Largest array file read [bytes]."""


def _kind_of(path: Path, what: str) -> str:
    """ "npy" or "npz" from the file's first bytes (not its suffix)."""
    if not path.exists():
        raise ConfigError(f"{what} file {str(path)!r} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {str(path)!r} is not a file")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ConfigError(f"{what} file {str(path)!r} is {size} bytes (> {MAX_FILE_BYTES})")
    try:
        with path.open("rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise ConfigError(f"cannot read {what} file {str(path)!r}: {exc.strerror}") from None
    if head.startswith(NPY_MAGIC):
        return "npy"
    if head.startswith(ZIP_MAGIC):
        return "npz"
    raise ConfigError(
        f"{what} file {str(path)!r} is not a NumPy .npy or .npz file (it starts with {head[:8]!r})"
    )


def check_numeric(array: ArrayLike, what: str) -> np.ndarray:
    """``array`` as float64 if its dtype is real numeric (bool, int, float), else refused.

    Raises:
        ConfigError: complex, structured, object, string or datetime data.
    """
    a = np.asarray(array)
    if a.dtype.names is not None:
        raise ConfigError(
            f"{what} is a structured array (fields {list(a.dtype.names)}); want plain numbers"
        )
    if a.dtype.kind == "c":
        raise ConfigError(f"{what} has complex dtype {a.dtype}; want real numbers [m]/[rad]")
    if a.dtype.kind not in "biuf":
        raise ConfigError(f"{what} has dtype {a.dtype}; want real numbers (float)")
    return a.astype(np.float64, copy=False)


def check_shape(
    array: np.ndarray, tail: Sequence[int], what: str, *, allow_single: bool = True
) -> np.ndarray:
    """``array`` as (N, *tail); a single (*tail) becomes N = 1 when ``allow_single``.

    Raises:
        ConfigError: another shape, or N = 0 (an empty array).
    """
    tail = tuple(tail)
    a = array
    if allow_single and a.shape == tail:
        a = a[None]
    if a.ndim != len(tail) + 1 or a.shape[1:] != tail:
        want = ", ".join(["N", *map(str, tail)])
        single = f" or {tail}" if allow_single else ""
        raise ConfigError(f"{what} must have shape ({want}){single}, got {a.shape}")
    if a.shape[0] == 0:
        raise ConfigError(f"{what} is empty (shape {a.shape}); want at least one frame")
    return a


def finite_rows(array: np.ndarray) -> np.ndarray:
    """(N,) bool: rows whose every value is finite."""
    return np.all(np.isfinite(array.reshape(array.shape[0], -1)), axis=1)


def load_array(
    path: str | Path,
    what: str,
    *,
    tail: Sequence[int],
    npz_keys: Sequence[str] = (),
    allow_single: bool = True,
    any_single_key: bool = True,
) -> np.ndarray:
    """A float64 (N, *tail) array from an ``.npy``, or from an ``.npz`` holding one of
    ``npz_keys`` (the first present) or a single array.

    Args:
        path: the file.
        what: what the array is, for messages ("keypoints").
        tail: the shape of one frame, e.g. (21, 3).
        npz_keys: keys accepted in an ``.npz``, in order of preference; empty: an
            ``.npz`` is refused (the option wants an ``.npy``).
        allow_single: accept one frame of shape ``tail`` as N = 1.
        any_single_key: accept an ``.npz`` whose only array has another name.

    Raises:
        ConfigError: see the module docstring.
    """
    path = Path(path)
    kind = _kind_of(path, what)
    label = f"{what} in {str(path)!r}"
    try:
        if kind == "npy":
            if path.suffix.lower() == ".npz":
                raise ConfigError(f"{what} file {str(path)!r} is an .npy file named .npz")
            raw = np.load(path, allow_pickle=False)
        else:
            if not npz_keys:
                raise ConfigError(
                    f"{what} file {str(path)!r} is an .npz archive; this option wants an "
                    ".npy array file"
                )
            with np.load(path, allow_pickle=False) as data:
                keys = list(data.keys())
                key = next((k for k in npz_keys if k in keys), None)
                if key is None and len(keys) == 1 and any_single_key:
                    key = keys[0]
                if key is None:
                    raise ConfigError(
                        f"{str(path)!r} holds no {what} array: want one of "
                        f"{', '.join(map(repr, npz_keys))}; it has {keys or 'no arrays'}"
                    )
                label = f"{what} {key!r} in {str(path)!r}"
                raw = data[key]
    except ConfigError:
        raise
    except ValueError as exc:  # pickled objects (allow_pickle=False), bad headers
        raise ConfigError(f"cannot read {what} file {str(path)!r}: {exc}") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise ConfigError(f"cannot read {what} file {str(path)!r}: {exc}") from None
    return check_shape(check_numeric(raw, label), tail, label, allow_single=allow_single)


__all__ = [
    "MAX_FILE_BYTES",
    "NPY_MAGIC",
    "ZIP_MAGIC",
    "check_numeric",
    "check_shape",
    "finite_rows",
    "load_array",
]
