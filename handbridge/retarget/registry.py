"""The shipped robot configs: which robots and sides exist, and the config of each.

`shipped_configs` lists ``handbridge/data/robots/*.yaml`` (package data, `CONFIG_DIR`);
`known_robots` names the robots and their sides; `config_for` loads one.
"""

from __future__ import annotations

from pathlib import Path

from handbridge.errors import RetargetConfigError, choices
from handbridge.hand.joints import Side
from handbridge.resources import data_path
from handbridge.retarget.config import RetargetConfig, load_config

CONFIG_DIR = data_path("robots")
"""Folder of the shipped configs (``handbridge/data/robots``, package data)."""


def shipped_configs() -> dict[str, Path]:
    """The shipped configs by name (file stem), from `CONFIG_DIR`."""
    if not CONFIG_DIR.is_dir():
        return {}
    return {p.stem: p for p in sorted(CONFIG_DIR.glob("*.yaml"))}


def known_robots() -> dict[str, tuple[str, ...]]:
    """Robot names the CLI knows, with their sides: ``{"allegro": ("left", "right"), ...}``.

    A config called ``<robot>_<side>.yaml`` gives robot ``<robot>`` that side; any other
    stem is a single-sided robot (``robotiq_2f85``).
    """
    out: dict[str, set[str]] = {}
    for stem in shipped_configs():
        robot, _, side = stem.rpartition("_")
        if side in ("right", "left") and robot:
            out.setdefault(robot, set()).add(side)
        else:
            out.setdefault(stem, set()).add("right")
    return {k: tuple(sorted(v)) for k, v in sorted(out.items())}


UNSUPPORTED: dict[tuple[str, str], str] = {}
"""Robot/side combinations of the shipped configs that are known not to work, with the
reason (none: the LEAP left hand, whose palm mesh is missing here, has no shipped config;
`handbridge.retarget.catalog` derives one from the model with the right palm mirrored)."""


def config_for(robot: str, side: Side = "right") -> RetargetConfig:
    """The shipped config of ``robot`` (a name from `known_robots`) and ``side``.

    Raises:
        RetargetConfigError: Unknown robot (lists the known ones) or side, or a known
            unsupported combination (says why).
    """
    known = known_robots()
    if (robot, side) in UNSUPPORTED:
        raise RetargetConfigError(f"robot {robot!r} side {side!r}: {UNSUPPORTED[robot, side]}")
    if robot not in known:
        raise RetargetConfigError(f"unknown robot {robot!r}; known robots: {choices(known)}")
    sides = known[robot]
    configs = shipped_configs()
    if robot in configs:
        return load_config(configs[robot])
    if side not in sides:
        raise RetargetConfigError(
            f"robot {robot!r} has no {side!r} config; sides: {choices(sides)}"
        )
    return load_config(configs[f"{robot}_{side}"])


__all__ = [
    "CONFIG_DIR",
    "UNSUPPORTED",
    "config_for",
    "known_robots",
    "shipped_configs",
]
