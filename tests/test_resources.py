"""Package data: every shipped file is found through importlib.resources and is in the wheel."""

from __future__ import annotations

import fnmatch
import importlib.util
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from handbridge.hand.config import DEFAULT_HAND_CONFIG_FILE
from handbridge.resources import data_path
from handbridge.retarget.registry import CONFIG_DIR, shipped_configs
from handbridge.sim.scenes import SCENES, scenes_dir
from handbridge.stereo.defaults import DEFAULT_RIG_FILE, THESIS_RIG_FILE
from handbridge.vision.skin import default_model_path

REPO = Path(__file__).resolve().parents[1]


def _loaded_files() -> list[Path]:
    """Every data file the package's loaders open."""
    scenes = [scenes_dir() / "table.xml"]
    scenes += [scenes_dir() / i.object_file for i in SCENES.values() if i.object_file]
    return [
        default_model_path(),
        DEFAULT_HAND_CONFIG_FILE,
        DEFAULT_RIG_FILE,
        THESIS_RIG_FILE,
        *shipped_configs().values(),
        *scenes,
    ]


def _shipped() -> list[str]:
    """Every file under ``handbridge/data``, relative to the package folder."""
    package = data_path().parent
    return sorted(
        p.relative_to(package).as_posix()
        for p in data_path().rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )


def test_every_loaded_file_is_package_data() -> None:
    assert len(shipped_configs()) >= 6 and data_path("robots") == CONFIG_DIR
    for path in _loaded_files():
        assert path.is_file(), path
        assert path.resolve().is_relative_to(data_path().resolve()), path


def test_package_data_globs_cover_every_shipped_file() -> None:
    # A data file that no glob in pyproject.toml matches would be missing from the wheel.
    globs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["handbridge"]
    unmatched = [f for f in _shipped() if not any(fnmatch.fnmatch(f, g) for g in globs)]
    assert not unmatched, f"add package-data globs in pyproject.toml for {unmatched}"


def test_no_second_copy_at_the_top_level() -> None:
    # The data live once, in handbridge/data; a file under the old top-level folders (from
    # a merge, say) would be read by nothing.
    stray = [str(p) for d in ("models", "calib", "scenes") for p in (REPO / d).rglob("*")]
    assert not [p for p in stray if Path(p).is_file()], f"move into handbridge/data: {stray}"


def test_the_wheel_holds_every_data_file(tmp_path: Path) -> None:
    try:
        import setuptools
    except ImportError:
        pytest.skip("setuptools is not installed (optional resource: the [test] extra)")
    major, minor = (int(v) for v in setuptools.__version__.split(".")[:2])
    if (major, minor) < (70, 1) and importlib.util.find_spec("wheel") is None:
        pytest.skip("setuptools < 70.1 without 'wheel' cannot build wheels (the [test] extra)")
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(REPO / "pyproject.toml", src)
    shutil.copy(REPO / "README.md", src)
    shutil.copytree(
        REPO / "handbridge",
        src / "handbridge",
        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"),
    )
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
    done = subprocess.run(
        [*cmd, "-w", str(tmp_path / "out"), str(src)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (wheel,) = (tmp_path / "out").glob("handbridge-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f"handbridge/{f}" for f in _shipped() if f"handbridge/{f}" not in names]
    assert not missing, f"not in the wheel: {missing}"
    assert "handbridge/py.typed" in names
