"""Per-robot retargeting configs: `RetargetConfig` and the one YAML loader.

A config (``handbridge/data/robots/<name>.yaml``) says which robot model to load, which human
fingertips drive which robot sites (and where to add those sites when the model has none),
how human keypoints are scaled and placed into the robot palm frame, the joint-space map,
the joints to freeze and couple, the geom pairs to keep apart, the IK, safety and filter
settings. `load_config` reads it with ``yaml.safe_load``; `RetargetConfig.validate` checks
every name against the model and lists what exists when one is wrong. The sections are
frozen settings of their own (`handbridge.retarget.settings`, `handbridge.retarget.scaling`);
the shipped configs are found by `handbridge.retarget.registry`.

Units: metres, radians, seconds, hertz.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import yaml

from handbridge.errors import RetargetConfigError, RobotModelError, choices
from handbridge.hand.joints import Finger
from handbridge.methods import RETARGET_METHODS
from handbridge.methods import RetargetMethod as Method
from handbridge.retarget.robot import RobotHand, SiteSpec
from handbridge.retarget.scaling import HandScaling
from handbridge.retarget.settings import (
    CollisionGuard,
    CouplingSpec,
    FilterSettings,
    FingertipSpec,
    GripperSettings,
    IKSettings,
    JointMapEntry,
    PinchSettings,
    RobotSource,
    SafetySettings,
)

RobotKind = Literal["hand", "gripper"]


@dataclass(frozen=True)
class RetargetConfig:
    """Everything needed to retarget a human hand onto one robot."""

    name: str
    """Config name (``allegro_right``)."""
    robot: RobotSource
    """Where the model comes from."""
    kind: RobotKind = "hand"
    """``hand`` or ``gripper``."""
    display_name: str = ""
    """Human-readable name."""
    palm_body: str = ""
    """Robot body whose frame the targets are expressed in."""
    fingertips: tuple[FingertipSpec, ...] = ()
    """Human fingertip -> robot site."""
    scaling: HandScaling = field(default_factory=HandScaling)
    """Hand frame -> palm frame map with hand-size scale."""
    joint_map: tuple[JointMapEntry, ...] = ()
    """Joint-space map for the ``joint_map`` retargeter."""
    freeze: tuple[tuple[str, float], ...] = ()
    """Joints held fixed by the retargeters (name, value [rad])."""
    couplings: tuple[CouplingSpec, ...] = ()
    """Joint couplings the IK enforces."""
    collision: CollisionGuard = field(default_factory=CollisionGuard)
    """Geom pairs the IK keeps apart."""
    ik: IKSettings = field(default_factory=IKSettings)
    """Fingertip IK settings."""
    safety: SafetySettings = field(default_factory=SafetySettings)
    """Output guarantees."""
    filter: FilterSettings = field(default_factory=FilterSettings)
    """Optional jitter filter."""
    gripper: GripperSettings | None = None
    """Gripper settings (kind ``gripper`` only)."""
    pinch: PinchSettings = field(default_factory=PinchSettings)
    """Pinch preservation of the fingertip retargeter."""
    default_method: Method = "fingertip"
    """Retargeter used when none is asked for."""
    path: str = ""
    """The YAML file this was read from ('' if built in code)."""

    def __post_init__(self) -> None:
        if self.kind not in get_args(RobotKind):
            raise RetargetConfigError(
                f"kind {self.kind!r} is invalid; valid: {choices(get_args(RobotKind))}"
            )
        if self.default_method not in RETARGET_METHODS:
            raise RetargetConfigError(
                f"default_method {self.default_method!r} is invalid; "
                f"valid: {choices(RETARGET_METHODS)}"
            )
        fingers = [f.finger for f in self.fingertips]
        if len(set(fingers)) != len(fingers):
            raise RetargetConfigError(f"{self.name}: a finger is listed twice in {fingers}")
        if self.kind == "hand" and not self.fingertips:
            raise RetargetConfigError(f"{self.name}: a hand config needs fingertips")
        if self.kind == "gripper" and self.gripper is None:
            object.__setattr__(self, "gripper", GripperSettings())

    @property
    def fingers(self) -> tuple[Finger, ...]:
        """The human fingers this config uses, in config order."""
        return tuple(f.finger for f in self.fingertips)

    @property
    def tip_sites(self) -> tuple[str, ...]:
        """The robot fingertip sites, in `fingers` order."""
        return tuple(f.site for f in self.fingertips)

    @property
    def tip_keypoints(self) -> np.ndarray:
        """(k,) indices of the human tip keypoints, in `fingers` order."""
        return np.array([f.keypoint for f in self.fingertips], dtype=int)

    @property
    def freeze_dict(self) -> dict[str, float]:
        """The frozen joints as a dict."""
        return dict(self.freeze)

    def model_path(self) -> Path | None:
        """The model file (resolved against the config's folder), or None for Menagerie."""
        if self.robot.file is None:
            return None
        p = Path(os.path.expanduser(self.robot.file))
        if not p.is_absolute() and self.path:
            p = Path(self.path).parent / p
        return p

    def build_robot(self) -> RobotHand:
        """Load the robot, add the fingertip sites the model lacks, and validate every name.

        Raises:
            RobotModelError: The model cannot be loaded or compiled.
            RetargetConfigError: The config names a joint, body or site the model lacks
                (the message lists what exists).
        """
        sites = [SiteSpec(f.site, f.body, f.pos) for f in self.fingertips if f.body is not None]
        bodies_needed = {f.body for f in self.fingertips if f.body is not None}
        if self.robot.menagerie is not None:
            base = RobotHand.load(self.robot.menagerie, self.robot.side)
        else:
            path = self.model_path()
            if path is None:  # unreachable: RobotSource requires one of the two
                raise RetargetConfigError(f"{self._where()}: robot has neither menagerie nor file")
            base = RobotHand.from_file(path, side=self.robot.side, name=self.name)
        if self.collision.exclude_resting:
            base, _ = base.exclude_resting_contacts()
        missing = sorted(b for b in bodies_needed if b not in base.body_names)
        if missing:
            raise RetargetConfigError(
                f"{self._where()}: fingertip body {missing[0]!r} does not exist in "
                f"{base.source}; bodies: {choices(base.body_names)}"
            )
        try:
            robot = base.with_sites(sites)
        except RobotModelError as exc:
            raise RetargetConfigError(f"{self._where()}: {exc}") from None
        self.validate(robot)
        return robot

    def _where(self) -> str:
        return f"config {self.path or self.name}"

    def validate(self, robot: RobotHand) -> None:
        """Check every name of the config against ``robot``; the error lists what exists."""
        joints = set(robot.joint_names)
        bodies = set(robot.body_names) | {"world"}
        sites = set(robot.site_names)

        def need(kind: str, name: str, valid: set[str], where: str) -> None:
            if name not in valid:
                raise RetargetConfigError(
                    f"{self._where()}: {where} names {kind} {name!r}, which does not exist in "
                    f"{robot.source}; {kind}s: {choices(valid)}"
                )

        if self.palm_body:
            need("body", self.palm_body, bodies, "palm_body")
        for f in self.fingertips:
            need("site", f.site, sites, f"fingertips.{f.finger}")
        for e in self.joint_map:
            need("joint", e.robot, joints, f"joint_map ({e.human})")
        for name, _ in self.freeze:
            need("joint", name, joints, "freeze")
        for c in self.couplings:
            need("joint", c.joint, joints, "couplings")
            need("joint", c.follows, joints, "couplings")
        for b in self.collision.bodies:
            need("body", b, bodies, "collision.pairs")
        if self.gripper is not None and self.kind == "gripper":
            need("body", self.gripper.left_pad, bodies, "gripper.left_pad")
            need("body", self.gripper.right_pad, bodies, "gripper.right_pad")

    def replace(self, **changes: Any) -> RetargetConfig:
        """A copy with top-level fields replaced (configs are never mutated)."""
        return dataclasses.replace(self, **changes)


_SECTIONS: dict[str, type] = {
    "scaling": HandScaling,
    "collision": CollisionGuard,
    "ik": IKSettings,
    "safety": SafetySettings,
    "filter": FilterSettings,
    "gripper": GripperSettings,
    "pinch": PinchSettings,
}


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise RetargetConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    valid = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - valid)
    if unknown:
        raise RetargetConfigError(
            f"{where}: unknown key {unknown[0]!r}; valid keys: {choices(valid)}"
        )
    try:
        return cls(**data)
    except TypeError as exc:
        raise RetargetConfigError(f"{where}: {exc}") from None


def config_from_dict(data: Mapping[str, Any], path: str = "") -> RetargetConfig:
    """Build a `RetargetConfig` from parsed YAML (the schema of ``data/robots/*.yaml``)."""
    where = path or "config"
    if not isinstance(data, Mapping):
        raise RetargetConfigError(f"{where}: top level must be a mapping")
    d = dict(data)
    valid = {f.name for f in dataclasses.fields(RetargetConfig)} - {"path"}
    unknown = sorted(set(d) - valid)
    if unknown:
        raise RetargetConfigError(
            f"{where}: unknown key {unknown[0]!r}; valid keys: {choices(valid)}"
        )
    if "name" not in d or "robot" not in d:
        raise RetargetConfigError(f"{where}: 'name' and 'robot' are required")
    d["robot"] = _build(RobotSource, d["robot"], f"{where}: robot")
    tips = d.get("fingertips", {}) or {}
    if not isinstance(tips, Mapping):
        raise RetargetConfigError(f"{where}: fingertips must map finger -> {{site, body, pos}}")
    d["fingertips"] = tuple(
        _build(FingertipSpec, {"finger": finger, **(spec or {})}, f"{where}: fingertips.{finger}")
        for finger, spec in tips.items()
    )
    d["joint_map"] = tuple(
        _build(JointMapEntry, e, f"{where}: joint_map[{i}]")
        for i, e in enumerate(d.get("joint_map", []) or [])
    )
    d["couplings"] = tuple(
        _build(CouplingSpec, e, f"{where}: couplings[{i}]")
        for i, e in enumerate(d.get("couplings", []) or [])
    )
    freeze = d.get("freeze", {}) or {}
    if not isinstance(freeze, Mapping):
        raise RetargetConfigError(f"{where}: freeze must map joint -> value [rad]")
    d["freeze"] = tuple((str(k), float(v)) for k, v in freeze.items())
    for key, cls in _SECTIONS.items():
        if key in d and d[key] is not None:
            section = dict(d[key])
            if key == "collision":
                section["pairs"] = _pairs(section.get("pairs", []), where)
            if key == "scaling" and isinstance(section.get("finger_scales"), Mapping):
                section["finger_scales"] = tuple(section["finger_scales"].items())
            if key == "scaling" and isinstance(section.get("finger_offsets"), Mapping):
                section["finger_offsets"] = tuple(section["finger_offsets"].items())
            d[key] = _build(cls, section, f"{where}: {key}")
        elif key in d:
            del d[key]
    return RetargetConfig(**d, path=path)


def _pairs(raw: Any, where: str) -> tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]:
    out = []
    for i, pair in enumerate(raw or []):
        if not isinstance(pair, Sequence) or len(pair) != 2:
            raise RetargetConfigError(f"{where}: collision.pairs[{i}] must be [[bodies], [bodies]]")
        a, b = pair
        out.append((tuple(str(x) for x in a), tuple(str(x) for x in b)))
    return tuple(out)


def load_config(path: str | os.PathLike[str]) -> RetargetConfig:
    """Read a retarget config YAML file (``yaml.safe_load``) into a `RetargetConfig`."""
    p = Path(path)
    if not p.is_file():
        raise RetargetConfigError(f"retarget config not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise RetargetConfigError(f"retarget config {p}: invalid YAML: {exc}") from None
    return config_from_dict(data, str(p))


__all__ = [
    "Method",
    "RetargetConfig",
    "RobotKind",
    "config_from_dict",
    "load_config",
]
