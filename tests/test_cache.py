"""The compiled kernels are cached in the user cache directory, never beside the modules."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from handbridge.cache import cache_root, numba_cache_dir

REPO = Path(__file__).resolve().parents[1]

KERNEL = """
from handbridge.jit import njit

@njit
def twice(x):
    return 2.0 * x
"""


def test_cache_root_order(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("HANDBRIDGE_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert cache_root() == Path.home() / ".cache" / "handbridge"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert numba_cache_dir() == tmp_path / "xdg" / "handbridge" / "numba"
    monkeypatch.setenv("HANDBRIDGE_CACHE", str(tmp_path / "own"))
    assert numba_cache_dir() == tmp_path / "own" / "numba"


@pytest.mark.parametrize("numba_first", [False, True])
def test_kernels_cache_under_handbridge_cache(tmp_path: Path, numba_first: bool) -> None:
    (tmp_path / "kern.py").write_text(KERNEL)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env.update(HANDBRIDGE_CACHE=str(tmp_path / "cache"), NUMBA_DISABLE_JIT="0")
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(REPO)])
    code = ("import numba; " if numba_first else "") + "import kern; print(kern.twice(2.0))"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "4.0"
    cached = list((tmp_path / "cache" / "numba").rglob("kern.twice-*.nbi"))
    assert len(cached) == 1, sorted((tmp_path / "cache").rglob("*"))
    beside = [p.name for p in tmp_path.rglob("*.nb?") if "cache" not in p.parts]
    assert not beside, f"kernel cache files beside the module: {beside}"
