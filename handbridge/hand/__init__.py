"""Human hand model (thesis 4.1): joint layout, anthropometry, forward kinematics and the
closed-form inverse kinematics of every finger, and `HandPose`, the value it produces.

Uses nothing of the other stages.
"""

from handbridge.hand.config import HandModelConfig, load_hand_config
from handbridge.hand.ik import CLAMP_TOLERANCE, FingerIK, finger_tips, pip_from_reach, solve_fingers
from handbridge.hand.joints import (
    BASE_INDICES,
    BONES,
    FINGER_KEYPOINTS,
    FINGERS,
    JOINT_NAMES,
    KEYPOINT_NAMES,
    PALM_EDGES,
    PALM_INDICES,
    SIDES,
    TIP_INDICES,
    Finger,
    Side,
)
from handbridge.hand.model import FIT_MODES, FitMode, HandModel, IKBatch, KeypointIK
from handbridge.hand.pose import HandPose, random_rigid_transforms
from handbridge.hand.profile import HandProfile, load_profile, save_profile

__all__ = [
    "BASE_INDICES",
    "BONES",
    "CLAMP_TOLERANCE",
    "FINGERS",
    "FINGER_KEYPOINTS",
    "FIT_MODES",
    "JOINT_NAMES",
    "KEYPOINT_NAMES",
    "PALM_EDGES",
    "PALM_INDICES",
    "SIDES",
    "TIP_INDICES",
    "Finger",
    "FingerIK",
    "FitMode",
    "HandModel",
    "HandModelConfig",
    "HandPose",
    "HandProfile",
    "IKBatch",
    "KeypointIK",
    "Side",
    "finger_tips",
    "load_hand_config",
    "load_profile",
    "pip_from_reach",
    "random_rigid_transforms",
    "save_profile",
    "solve_fingers",
]
