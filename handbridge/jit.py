"""Compiled per-frame kernels: one place that decides how handbridge uses numba.

The hot loops that numpy cannot vectorise well (dynamic-time-warping recursions, the
single-hand closed-form IK, per-pixel contour work) are written as plain Python functions
over scalars and arrays and compiled with :func:`njit`. Compiled code is cached on disk in
the user cache directory (`handbridge.cache.numba_cache_dir`: ``$HANDBRIDGE_CACHE/numba``,
else ``$XDG_CACHE_HOME/handbridge/numba`` or ``~/.cache/handbridge/numba``; a
``NUMBA_CACHE_DIR`` the user set wins), never in the package tree, so only the first
process after an install pays the compile time (``python -m handbridge.warmup`` pays it
up front); the kernels release the GIL so a caller's threads may overlap them.

Setting the environment variable ``NUMBA_DISABLE_JIT=1`` runs every kernel as plain
Python (slow, but useful in a debugger); results are the same.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar, cast

from handbridge.cache import numba_cache_dir

# numba reads NUMBA_CACHE_DIR when it is first imported, and this module is the only one
# of handbridge that imports it: the cache goes to the user cache directory, not beside
# the modules (inside site-packages for an installed package).
os.environ.setdefault("NUMBA_CACHE_DIR", str(numba_cache_dir()))

import numba

_config: Any = numba.config  # (its settings are read from the environment, untyped)
if not _config.CACHE_DIR:  # numba was imported before handbridge set the variable
    _config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]

F = TypeVar("F", bound=Callable[..., Any])


def njit(func: F) -> F:
    """Compile ``func`` in numba's nopython mode, cached on disk, GIL released.

    Functions without a source file (defined in ``exec``'d code) are compiled uncached.
    """
    cache = not func.__code__.co_filename.startswith("<")
    return cast(F, numba.njit(cache=cache, nogil=True)(func))


def njit_inline(func: F) -> F:
    """`njit`, and inlined into the compiled functions that call it: for small helpers
    called in tight loops with many array arguments, where the call itself (argument
    passing, reference counts) would cost more than the work."""
    cache = not func.__code__.co_filename.startswith("<")
    return cast(F, numba.njit(cache=cache, nogil=True, inline="always")(func))
