"""Test-suite set-up: headless GL backend, hermetic robot models, shared data paths."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from handbridge.glbackend import select_gl_backend

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"

# Robot models come from ../shared/menagerie (no network in tests), the GL backend is
# chosen before anything imports mujoco.
if (SHARED / "menagerie").is_dir():
    os.environ.setdefault("MENAGERIE_ROOT", str(SHARED / "menagerie"))
select_gl_backend()


def shared_path(*parts: str) -> Path:
    """A path under ../shared, skipping the test (with the reason) when it is absent."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"optional resource missing: ../shared/{'/'.join(parts)} (not on this machine)")
    return path


def load_benchmark(name: str) -> ModuleType:
    """The module of ``benchmarks/<name>.py`` (the benchmarks are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def require_menagerie() -> Path:
    """The robot model tree, skipping (with the reason) when there is none."""
    root = os.environ.get("MENAGERIE_ROOT")
    if not root or not Path(root).is_dir():
        pytest.skip("optional resource missing: MENAGERIE_ROOT (robot models) is not set")
    return Path(root)


def require_detector() -> None:
    """Skip the whole module (with the reason) without the detector's runtime or model files."""
    from handbridge.vision.detector import missing_models

    if importlib.util.find_spec("ai_edge_litert") is None:
        pytest.skip(
            "optional resource missing: ai-edge-litert (the [vision] extra)",
            allow_module_level=True,
        )
    if missing_models():
        pytest.skip(
            f"optional resource missing: detector model files {missing_models()} "
            "(python -m handbridge.vision.detector install)",
            allow_module_level=True,
        )


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator; tests never use the global RNG."""
    return np.random.default_rng(20070615)


@pytest.fixture
def real_keypoints() -> np.ndarray:
    """The 621 real MediaPipe keypoint frames, (621, 21, 3) [m], from ../shared/data."""
    return np.load(shared_path("data", "human_hand_keypoints_right.npy"), allow_pickle=False)


class FakeViewer:
    """Stands in for `mujoco.viewer`'s passive handle: open for ``frames`` syncs."""

    def __init__(self, model: object, data: object, frames: int) -> None:
        self.model, self.data, self.frames = model, data, frames
        self.times: list[float] = []
        self.closed = False

    def is_running(self) -> bool:
        return len(self.times) < self.frames and not self.closed

    def sync(self) -> None:
        self.times.append(float(self.data.time))  # type: ignore[attr-defined]

    def close(self) -> None:
        self.closed = True
