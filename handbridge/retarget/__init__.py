"""Retargeting: human hand keypoints -> robot hand joint targets within limits, collision-free.

Robot hand models (`RobotHand`), per-robot configs (`RetargetConfig`, YAML in
``handbridge/data/robots``), retargeters behind one interface (`build_retargeter`: ``fingertip``
with mink, ``joint_map``, ``gripper``), the safety layer that guarantees every output
(`SafetyGuard`), the teleoperation safety over time (`TeleopSafety`: hold, ease, velocity
limits), jitter filters, and `RobotCommand`, the value they produce.
"""

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from handbridge.retarget.command import FLAGS, RobotCommand
    from handbridge.retarget.config import RetargetConfig, config_from_dict, load_config
    from handbridge.retarget.filters import LowPassFilter, OneEuroFilter, make_filter
    from handbridge.retarget.fingertip import FingertipRetargeter
    from handbridge.retarget.gripper import GripperRetargeter
    from handbridge.retarget.joint_map import JointMapRetargeter, human_joint_angles
    from handbridge.retarget.registry import (
        CONFIG_DIR,
        UNSUPPORTED,
        config_for,
        known_robots,
        shipped_configs,
    )
    from handbridge.retarget.retargeter import Retargeter, build_retargeter
    from handbridge.retarget.robot import (
        MENAGERIE_HANDS,
        ActuatorInfo,
        Coupling,
        FixedLink,
        RobotHand,
        SiteSpec,
        urdf_fixed_links,
    )
    from handbridge.retarget.safety import SafetyGuard, SafetyResult
    from handbridge.retarget.scaling import HandScaling
    from handbridge.retarget.settings import (
        CollisionGuard,
        CouplingSpec,
        FilterSettings,
        FingertipSpec,
        GripperSettings,
        IKSettings,
        JointMapEntry,
        RobotSource,
        SafetySettings,
    )
    from handbridge.retarget.summary import stack_commands, summarize
    from handbridge.retarget.teleop_safety import SafeTarget, SafetyConfig, TeleopSafety

_EXPORTS: dict[str, str] = {
    "ActuatorInfo": "robot",
    "CONFIG_DIR": "registry",
    "CollisionGuard": "settings",
    "Coupling": "robot",
    "CouplingSpec": "settings",
    "FLAGS": "command",
    "FilterSettings": "settings",
    "FingertipRetargeter": "fingertip",
    "FingertipSpec": "settings",
    "FixedLink": "robot",
    "GripperRetargeter": "gripper",
    "GripperSettings": "settings",
    "HandScaling": "scaling",
    "IKSettings": "settings",
    "JointMapEntry": "settings",
    "JointMapRetargeter": "joint_map",
    "LowPassFilter": "filters",
    "MENAGERIE_HANDS": "robot",
    "OneEuroFilter": "filters",
    "RetargetConfig": "config",
    "Retargeter": "retargeter",
    "RobotCommand": "command",
    "RobotHand": "robot",
    "RobotSource": "settings",
    "SafeTarget": "teleop_safety",
    "SafetyConfig": "teleop_safety",
    "SafetyGuard": "safety",
    "SafetyResult": "safety",
    "SafetySettings": "settings",
    "SiteSpec": "robot",
    "TeleopSafety": "teleop_safety",
    "UNSUPPORTED": "registry",
    "build_retargeter": "retargeter",
    "config_for": "registry",
    "config_from_dict": "config",
    "human_joint_angles": "joint_map",
    "known_robots": "registry",
    "load_config": "config",
    "make_filter": "filters",
    "shipped_configs": "registry",
    "stack_commands": "summary",
    "summarize": "summary",
    "urdf_fixed_links": "robot",
}
"""Public name -> the module of this package that defines it (imported on first use)."""


def __getattr__(name: str) -> Any:
    """Import the module that defines ``name`` on first use (PEP 562): importing this
    package (or one of its light modules, `teleop_safety`, `command`) stays cheap, no
    mujoco or mink until a robot is needed."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


__all__ = [
    "CONFIG_DIR",
    "FLAGS",
    "MENAGERIE_HANDS",
    "UNSUPPORTED",
    "ActuatorInfo",
    "CollisionGuard",
    "Coupling",
    "CouplingSpec",
    "FilterSettings",
    "FingertipRetargeter",
    "FingertipSpec",
    "FixedLink",
    "GripperRetargeter",
    "GripperSettings",
    "HandScaling",
    "IKSettings",
    "JointMapEntry",
    "JointMapRetargeter",
    "LowPassFilter",
    "OneEuroFilter",
    "RetargetConfig",
    "Retargeter",
    "RobotCommand",
    "RobotHand",
    "RobotSource",
    "SafeTarget",
    "SafetyConfig",
    "SafetyGuard",
    "SafetyResult",
    "SafetySettings",
    "SiteSpec",
    "TeleopSafety",
    "build_retargeter",
    "config_for",
    "config_from_dict",
    "human_joint_angles",
    "known_robots",
    "load_config",
    "make_filter",
    "shipped_configs",
    "stack_commands",
    "summarize",
    "urdf_fixed_links",
]
