"""Every robot name ``retarget --robot`` accepts, and the config each one gets.

A robot is named by
- a short name of a shipped, tuned config (``allegro``, ``shadow``, ``leap``,
  ``robotiq_2f85``: `handbridge.retarget.registry.known_robots`);
- a Menagerie name (``wonik_allegro``, ``shadow_dexee``...: every ``end_effector`` of the
  installed `mujoco_menagerie` registry) or its short alias (`ALIASES`): the shipped
  config where there is one for that side, else one derived from the model
  (`handbridge.retarget.derived_config`);
- an MJCF (``.xml``) or URDF (``.urdf``) path: a config derived from the file;
- a config YAML path (``.yaml``/``.yml``): that config.

`resolve_config` turns a name and a side into a `RetargetConfig`; `catalog` lists what
is known, for ``handbridge robots``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from handbridge.errors import RetargetConfigError, choices
from handbridge.retarget.config import RetargetConfig, load_config
from handbridge.retarget.registry import config_for, known_robots
from handbridge.retarget.robot import RobotHand, Side, menagerie_hands

SHIPPED_FOR: dict[str, str] = {
    "wonik_allegro": "allegro",
    "shadow_hand": "shadow",
    "leap_hand": "leap",
    "robotiq_2f85": "robotiq_2f85",
}
"""Menagerie name -> the shipped config's short name."""

ALIASES: dict[str, str] = {
    "allegro": "wonik_allegro",
    "shadow": "shadow_hand",
    "leap": "leap_hand",
    "dexee": "shadow_dexee",
    "aero": "tetheria_aero_hand_open",
    "2f85_v4": "robotiq_2f85_v4",
    "2f85": "robotiq_2f85",
    "umi": "umi_gripper",
    "sharpa": "sharpa_wave",
}
"""Short alias -> Menagerie name."""

MODEL_SUFFIXES = (".xml", ".mjcf", ".urdf")
CONFIG_SUFFIXES = (".yaml", ".yml")


@dataclass(frozen=True)
class CatalogEntry:
    """One robot and side ``handbridge robots`` lists.

    Attributes:
        menagerie: Menagerie name.
        side: ``right`` or ``left``.
        aliases: Other names that select it.
        shipped: The shipped config's name, or '' when the config is derived.
    """

    menagerie: str
    side: Side
    aliases: tuple[str, ...]
    shipped: str


def catalog() -> list[CatalogEntry]:
    """Every Menagerie hand and gripper, each side, with its aliases and shipped config."""
    shipped = known_robots()
    out = []
    for name, sides in sorted(menagerie_hands().items()):
        aliases = tuple(sorted(a for a, n in ALIASES.items() if n == name))
        short = SHIPPED_FOR.get(name, "")
        for side in sides:
            has = short in shipped and (side in shipped[short] or short == name)
            cfg = "" if not has else (short if short == name else f"{short}_{side}")
            out.append(CatalogEntry(name, side, aliases, cfg))  # type: ignore[arg-type]
    return out


def derive_for(robot: RobotHand, source: dict[str, str], name: str) -> RetargetConfig:
    """The derived config of a loaded model (its notes kept in the header)."""
    from handbridge.retarget.derived_config import derived_config

    return derived_config(robot, source, name, notes=robot.notes)


def resolve_config(robot: str, side: Side = "right", derive: bool = False) -> RetargetConfig:
    """The config for ``robot`` (any name of the module docstring) and ``side``.

    Args:
        robot: Short name, Menagerie name, alias, model path or config path.
        side: ``right`` or ``left`` (a file model is taken as it is, named this side).
        derive: Derive from the model even where a shipped config exists.

    Raises:
        RetargetConfigError: Unknown name (lists the known ones) or side.
        RobotModelError: The model cannot be loaded or has no recognisable fingers.
    """
    if side not in ("right", "left"):
        raise RetargetConfigError(f"side {side!r} is invalid; valid: {choices(['right', 'left'])}")
    p = Path(os.path.expanduser(robot))
    suffix = p.suffix.lower()
    if suffix in CONFIG_SUFFIXES:
        return load_config(p)
    if suffix in MODEL_SUFFIXES or p.is_file():
        hand = RobotHand.from_file(p, side=side)
        stem = p.stem if side in p.stem else f"{p.stem}_{side}"
        return derive_for(hand, {"file": str(p.resolve()), "side": side}, stem)
    hands = menagerie_hands()
    name = ALIASES.get(robot, robot)
    short = SHIPPED_FOR.get(name, robot if robot in known_robots() else "")
    shipped = known_robots()
    if not derive and short in shipped and (side in shipped[short] or short == name):
        return config_for(short, side)
    if name not in hands:
        valid = sorted({*hands, *ALIASES, *shipped})
        raise RetargetConfigError(
            f"unknown robot {robot!r}; known robots: {choices(valid)}, or a path to an "
            f"MJCF/URDF model ({', '.join(MODEL_SUFFIXES)}) or a config "
            f"({', '.join(CONFIG_SUFFIXES)})"
        )
    if side not in hands[name]:
        raise RetargetConfigError(
            f"robot {name!r} has no {side!r} side; it comes in {choices(hands[name])}"
        )
    hand = RobotHand.load(name, side)
    return derive_for(hand, {"menagerie": name, "side": side}, f"{name}_{side}")


__all__ = [
    "ALIASES",
    "SHIPPED_FOR",
    "CatalogEntry",
    "catalog",
    "derive_for",
    "resolve_config",
]
