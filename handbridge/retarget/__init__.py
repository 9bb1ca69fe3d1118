"""Retargeting: human hand keypoints -> robot hand joint targets within limits, collision-free.

Robot hand models (`RobotHand`), per-robot configs (`RetargetConfig`, YAML in
``models/robots``), retargeters behind one interface (`build_retargeter`), the safety layer
that guarantees every output, and jitter filters.
"""

from handbridge.retarget.robot import (
    MENAGERIE_HANDS,
    ActuatorInfo,
    Coupling,
    FixedLink,
    RobotHand,
    SiteSpec,
    urdf_fixed_links,
)

__all__ = [
    "MENAGERIE_HANDS",
    "ActuatorInfo",
    "Coupling",
    "FixedLink",
    "RobotHand",
    "SiteSpec",
    "urdf_fixed_links",
]
