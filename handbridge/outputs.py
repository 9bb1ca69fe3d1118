"""What commands write: output paths checked before any work, files written whole or
not at all, and JSON that is always valid.

- `check_output` runs first, before a command loads or computes anything: the path is
  not a folder, its suffix is one the writer produces (``name`` becomes ``name.npz``
  when the writer would add the suffix anyway, so the command can print the real name),
  the nearest existing parent is a writable folder, and an existing file is refused
  unless overwriting is allowed.
- `atomic_output` yields a temporary name in the same folder and renames it onto the
  target only when the block succeeds; on failure the temporary file is removed, so a
  later failure leaves nothing behind and an earlier file of the same name is untouched.
- `to_json` / `json_text` turn results into strict JSON: NaN and infinities become
  ``null`` (the documented sentinel), numpy scalars and arrays plain numbers and lists.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import ConfigError


def _nearest_existing(path: Path) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    return parent


def check_output(
    path: str | Path,
    what: str,
    *,
    suffixes: Sequence[str] = (),
    add_suffix: str | None = None,
    overwrite: bool = True,
    folder: bool = False,
) -> Path:
    """The output path to use, checked; raises before any work is done.

    Args:
        path: as given on the command line.
        what: the option, for messages ("--out").
        suffixes: accepted suffixes (lower case, with the dot); empty: any.
        add_suffix: appended when the path has none of ``suffixes`` (np.savez's rule).
        overwrite: whether an existing file may be replaced.
        folder: the output is a folder (``render --out DIR``), not a file.

    Raises:
        ConfigError: a folder where a file is wanted (or the reverse), a wrong suffix, a
            parent that is a file or not writable, an existing file without overwrite.
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise ConfigError(f"{what} {str(path)!r} is not a file name")
    if p.exists() and not p.is_dir() and not p.is_file():  # a device, a FIFO: never replaced
        raise ConfigError(f"{what} {str(p)!r} is not a regular file; give a file name")
    if add_suffix is not None and p.suffix.lower() not in suffixes:
        p = p.with_name(p.name + add_suffix)
    if suffixes and not folder and p.suffix.lower() not in suffixes:
        raise ConfigError(
            f"{what} {str(p)!r} has suffix {p.suffix or '(none)'!r}; valid: "
            f"{', '.join(repr(s) for s in suffixes)}"
        )
    if p.exists():
        if p.is_dir() and not folder:
            raise ConfigError(f"{what} {str(p)!r} is a folder; give a file name")
        if not p.is_dir() and folder:
            raise ConfigError(f"{what} {str(p)!r} is a file; give a folder name")
        if not p.is_dir() and not p.is_file():  # a device, a FIFO: never replaced
            raise ConfigError(f"{what} {str(p)!r} is not a regular file; give a file name")
        if not overwrite:
            raise ConfigError(f"{what} {str(p)!r} already exists; use --overwrite to replace it")
    parent = _nearest_existing(p)
    if not parent.is_dir():
        raise ConfigError(
            f"{what} {str(p)!r} is not writable: {str(parent)!r} is a file, not a folder"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} {str(p)!r}: folder {str(parent)!r} is not writable")
    return p


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) renamed onto it on success.

    Missing parent folders are created (and removed again on failure if they were made
    here); on any exception the temporary file or folder is deleted and ``path`` keeps
    what it held before.
    """
    target = Path(path)
    made: list[Path] = []
    parent = target.parent if str(target.parent) else Path(".")
    missing = parent
    while not missing.exists():
        made.append(missing)
        missing = missing.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the folder of {str(target)!r}: {exc.strerror}") from None
    tmp = parent / f".{target.stem}.{uuid.uuid4().hex[:8]}.partial{target.suffix}"
    try:
        try:
            yield tmp
            if not tmp.exists():
                raise ConfigError(f"nothing was written to {str(target)!r}")
            if target.is_dir() and tmp.is_dir():
                shutil.rmtree(target)
            os.replace(tmp, target)
        except OSError as exc:  # the disk, not the program: one line
            raise ConfigError(f"cannot write {str(target)!r}: {exc.strerror or exc}") from None
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        for folder in made:  # innermost first
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


def to_json(value: Any) -> Any:
    """``value`` with NaN/inf -> None, numpy values -> Python, tuples/sets -> lists."""
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, np.generic):
        return to_json(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def json_text(value: Any, indent: int | None = None) -> str:
    """Strict JSON text of ``value`` (see `to_json`); never ``NaN`` or ``Infinity``."""
    return json.dumps(to_json(value), indent=indent, allow_nan=False)


__all__ = ["atomic_output", "check_output", "json_text", "to_json"]
