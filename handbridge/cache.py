"""Where handbridge keeps what it can rebuild: the user cache directory, never the package.

The root is ``$HANDBRIDGE_CACHE`` when set, else ``$XDG_CACHE_HOME/handbridge``, else
``~/.cache/handbridge``. Today it holds ``numba/``, the compiled kernels (`handbridge.jit`);
deleting the folder is always safe (the kernels compile again on their next use).
"""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "HANDBRIDGE_CACHE"
"""The environment variable that overrides the cache root."""


def cache_root() -> Path:
    """The cache root folder (not created here)."""
    own = os.environ.get(CACHE_ENV)
    if own:
        return Path(own).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "handbridge"


def numba_cache_dir() -> Path:
    """The folder of numba's on-disk kernel cache: ``<cache root>/numba``."""
    return cache_root() / "numba"


__all__ = ["CACHE_ENV", "cache_root", "numba_cache_dir"]
