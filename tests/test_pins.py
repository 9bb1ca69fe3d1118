"""The installed test tools and libraries are the versions pinned in constraints.txt.

A stale pin (or a machine set up without ``-c constraints.txt``) shows here by name, so
a lint or type verdict that differs from CI's is explained before it is argued with.
"""

from __future__ import annotations

import importlib.metadata as md
from pathlib import Path

import pytest

CONSTRAINTS = Path(__file__).resolve().parents[1] / "constraints.txt"
# The packages whose version changes a test verdict: the linters and checkers themselves.
TOOLS = ("pytest", "ruff", "mypy", "types-pyyaml", "types-tqdm", "hypothesis")


def _pins() -> dict[str, str]:
    pins: dict[str, str] = {}
    for line in CONSTRAINTS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[name.strip().lower()] = version.strip()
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
