"""Retargeting: human hand keypoints -> robot hand joint targets within limits, collision-free.

Robot hand models (`RobotHand`), per-robot configs (`RetargetConfig`, YAML in
``handbridge/data/robots``), retargeters behind one interface (`build_retargeter`: ``fingertip``
with mink, ``joint_map``, ``gripper``), the safety layer that guarantees every output
(`SafetyGuard`), jitter filters, and `RobotCommand`, the value they produce.
"""

from handbridge.retarget.command import FLAGS, RobotCommand
from handbridge.retarget.config import (
    CONFIG_DIR,
    UNSUPPORTED,
    CollisionGuard,
    CouplingSpec,
    FilterSettings,
    FingertipSpec,
    GripperSettings,
    HandScaling,
    IKSettings,
    JointMapEntry,
    RetargetConfig,
    RobotSource,
    SafetySettings,
    config_for,
    config_from_dict,
    known_robots,
    load_config,
    shipped_configs,
)
from handbridge.retarget.filters import LowPassFilter, OneEuroFilter, make_filter
from handbridge.retarget.fingertip import FingertipRetargeter
from handbridge.retarget.gripper import GripperRetargeter
from handbridge.retarget.joint_map import JointMapRetargeter, human_joint_angles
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
from handbridge.retarget.summary import stack_commands, summarize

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
    "SafetyGuard",
    "SafetyResult",
    "SafetySettings",
    "SiteSpec",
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
