"""Every public name a subpackage exports exists, and the error root is shared."""

from __future__ import annotations

import importlib
import inspect

import pytest

import handbridge.errors as errors

PACKAGES = [
    "handbridge",
    "handbridge.stereo",
    "handbridge.hand",
    "handbridge.vision",
    "handbridge.vision.model_fit",
    "handbridge.render",
    "handbridge.retarget",
    "handbridge.sim",
    "handbridge.io",
]


@pytest.mark.parametrize("name", PACKAGES)
def test_all_names_exist(name: str) -> None:
    module = importlib.import_module(name)
    exported = getattr(module, "__all__", None)
    assert exported, f"{name} has no __all__"
    missing = [n for n in exported if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names missing attributes: {missing}"


def test_every_error_derives_from_the_root() -> None:
    classes = [
        c for _, c in inspect.getmembers(errors, inspect.isclass) if issubclass(c, Exception)
    ]
    assert len(classes) > 5
    for cls in classes:
        assert issubclass(cls, errors.HandbridgeError), cls


def test_choices_formats_sorted_reprs() -> None:
    assert errors.choices(["b", "a"]) == "'a', 'b'"


def test_closeable_closes_on_exit() -> None:
    from handbridge.closing import Closeable

    class Thing(Closeable):
        closed = 0

        def close(self) -> None:
            self.closed += 1

    with Thing() as thing:
        assert thing.closed == 0
    assert thing.closed == 1
