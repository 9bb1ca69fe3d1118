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


def test_check_fractions_names_the_field_and_its_value() -> None:
    from types import SimpleNamespace

    config = SimpleNamespace(rate=0.0, weight=1.0, gain=1.5)
    errors.check_fractions(config, ("rate", "weight"))  # both ends are in
    with pytest.raises(errors.ConfigError, match=r"^skin gain must be in \[0, 1\], got 1.5$"):
        errors.check_fractions(config, ("rate", "gain"), "skin ")
    with pytest.raises(errors.ConfigError, match="gain"):
        errors.check_fractions(SimpleNamespace(gain=float("nan")), ("gain",))


def test_index_of_finds_a_name_or_lists_the_valid_ones() -> None:
    names = ("b", "a")
    assert errors.index_of("a", names, errors.SimulationError, "joint", "the state") == 1
    with pytest.raises(errors.SimulationError) as info:
        errors.index_of("z", names, errors.SimulationError, "joint", "the state")
    assert str(info.value) == "joint 'z' is not in the state; valid: 'a', 'b'"


def test_closeable_closes_on_exit() -> None:
    from handbridge.closing import Closeable

    class Thing(Closeable):
        closed = 0

        def close(self) -> None:
            self.closed += 1

    with Thing() as thing:
        assert thing.closed == 0
    assert thing.closed == 1
