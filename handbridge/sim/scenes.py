"""The scene registry: MJCF scenes from ``data/scenes/`` that a robot hand is attached into.

Every scene is built on ``data/scenes/table.xml`` (floor, lights, cameras ``front``, ``side``,
``top``; the table top is the plane z = 0.40 m; site ``hand_mount`` at (0, 0, 0.60) where
a hand's root goes; site ``object_spawn`` on the table top). ``empty`` drops the table;
object scenes attach ``data/scenes/objects/<name>.xml`` at ``object_spawn``. Each object file
holds one body named ``object`` with a free joint ``object_joint``; attached, their names
gain the prefix ``object/``. A path to an MJCF file is a scene too: its object is its first
free-joint body (if any), and it should have a ``hand_mount`` site unless the caller
passes a mount pose.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco

from handbridge.errors import SimulationError, choices
from handbridge.resources import data_path

OBJECT_PREFIX = "object/"
"""Prefix of every name of an attached object file (its body is ``object/object``)."""

HAND_MOUNT_SITE = "hand_mount"
OBJECT_SPAWN_SITE = "object_spawn"


@dataclass(frozen=True)
class SceneInfo:
    """One registered scene.

    Attributes:
        name: Registry name.
        table: Whether the table is kept.
        object_file: Object MJCF relative to the scenes folder, or None for no object.
        description: One line for listings.
    """

    name: str
    table: bool
    object_file: str | None
    description: str


SCENES: dict[str, SceneInfo] = {
    s.name: s
    for s in (
        SceneInfo("empty", False, None, "floor, lights and cameras; no table, no object"),
        SceneInfo("table", True, None, "a 0.6 m table (top at z = 0.40 m), no object"),
        SceneInfo("cube", True, "objects/cube.xml", "a 5 cm, 100 g cube on the table"),
        SceneInfo("cylinder", True, "objects/cylinder.xml", "a standing 3 x 12 cm cylinder"),
        SceneInfo("sphere", True, "objects/sphere.xml", "a 3.5 cm ball on the table"),
        SceneInfo("mug", True, "objects/mug.xml", "a mug from primitives, handle along +x"),
    )
}
"""Registered scenes by name."""


def scenes_dir() -> Path:
    """The folder of the scene MJCF files: ``$HANDBRIDGE_SCENES``, else the shipped ones."""
    env = os.environ.get("HANDBRIDGE_SCENES")
    return Path(env) if env else data_path("scenes")


def _from_file(path: Path) -> mujoco.MjSpec:
    if not path.is_file():
        raise SimulationError(f"scene file not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise SimulationError(f"scene file {path} does not parse: {exc}") from None


def load_scene(scene: str | os.PathLike[str]) -> mujoco.MjSpec:
    """An editable spec of a scene.

    Args:
        scene: A name in `SCENES` or a path to an MJCF file (``.xml``).

    Raises:
        SimulationError: for an unknown name (listing the valid ones) or a bad file.
    """
    text = os.fspath(scene)
    if text not in SCENES:
        if text.lower().endswith(".xml"):
            return _from_file(Path(text))
        raise SimulationError(
            f"unknown scene {text!r}; valid: {choices(SCENES)} (or a path to an MJCF .xml file)"
        )
    info = SCENES[text]
    root = scenes_dir()
    spec = _from_file(root / "table.xml")
    if not info.table:
        spec.delete(spec.body("table"))
    if info.object_file is not None:
        obj = _from_file(root / info.object_file)
        spec.attach(obj, prefix=OBJECT_PREFIX, site=spec.site(OBJECT_SPAWN_SITE))
    return spec


__all__ = [
    "HAND_MOUNT_SITE",
    "OBJECT_PREFIX",
    "OBJECT_SPAWN_SITE",
    "SCENES",
    "SceneInfo",
    "load_scene",
    "scenes_dir",
]
