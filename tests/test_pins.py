"""The installed test tools and libraries are the versions pinned in constraints.txt.

A stale pin (or a machine set up without ``-c constraints.txt``) shows here by name, so
a lint or type verdict that differs from CI's is explained before it is argued with.
"""

from __future__ import annotations

import importlib.metadata as md
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

CONSTRAINTS = Path(__file__).resolve().parents[1] / "constraints.txt"
# The packages whose version changes a test verdict: the linters and checkers themselves.
TOOLS = ("pytest", "ruff", "mypy", "types-pyyaml", "types-tqdm", "hypothesis")


def _pins() -> dict[str, str]:
    pins: dict[str, str] = {}
    for line in CONSTRAINTS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[canonicalize_name(name.strip())] = version.strip()
    return pins


def test_constraints_pin_every_tool() -> None:
    pins = _pins()
    assert all(pins.get(t) for t in TOOLS), f"unpinned tools: {set(TOOLS) - set(pins)}"


@pytest.mark.parametrize("name", TOOLS)
def test_installed_tool_matches_pin(name: str) -> None:
    want = _pins()[name]
    try:
        have = md.version(name)
    except md.PackageNotFoundError:
        pytest.skip(f"{name} is not installed (optional resource: the [test] extra)")
    assert have == want, (
        f"{name} {have} is installed but constraints.txt pins {want}: "
        "rerun 'bash .ci/setup --test', or move the pin"
    )


def _requirements(extras: bool = True) -> list[Requirement]:
    project = tomllib.loads((CONSTRAINTS.parent / "pyproject.toml").read_text())["project"]
    test = project["optional-dependencies"]["test"] if extras else []
    return [Requirement(r) for r in project["dependencies"] + test]


def test_pins_lie_within_the_declared_ranges() -> None:
    # A pin outside pyproject's range (a bound moved without the pin, or the reverse) means
    # CI installs what the package says it does not support, or cannot install at all.
    pins = _pins()
    outside = [
        f"{req} (pinned {pins[name]})"
        for req in _requirements()
        if (name := canonicalize_name(req.name)) in pins and pins[name] not in req.specifier
    ]
    unpinned = [req.name for req in _requirements() if canonicalize_name(req.name) not in pins]
    assert not outside and not unpinned, f"outside: {outside}; not pinned: {unpinned}"


def test_runtime_upper_bounds() -> None:
    # Every runtime dependency but the calendar-versioned model data has an upper bound.
    unbounded = [
        str(req)
        for req in _requirements(extras=False)
        if req.name != "mujoco-menagerie"
        and not any(s.operator in ("<", "==") for s in req.specifier)
    ]
    assert not unbounded, f"add an upper bound (the next major) to {unbounded}"


@pytest.mark.parametrize("req", _requirements(extras=False), ids=str)
def test_installed_runtime_version_is_in_range(req: Requirement) -> None:
    try:
        have = md.version(req.name)
    except md.PackageNotFoundError:
        pytest.skip(f"{req.name} is not installed (optional resource: the [test] extra)")
    assert have in req.specifier, f"{req.name} {have} is installed but pyproject.toml asks {req}"
