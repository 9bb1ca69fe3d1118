"""Simulation: the robot hand in MuJoCo tracking retargeted commands, and grasp quality.

`HandSimulation` attaches a `handbridge.retarget.RobotHand` into a scene from ``data/scenes/``
(`SCENES`), drives its position actuators by joint name and reports a `SimState` per frame
with the robot-object contacts and GraspIt's epsilon and volume qualities
(`grasp_quality`).
"""

from handbridge.sim.actuators import undriven_joints
from handbridge.sim.base import BASE_MODES, FloatingBaseConfig
from handbridge.sim.config import MAX_TIMESTEP, SimConfig, mount_from_pose
from handbridge.sim.epsilon import EpsilonSearch, epsilon_search
from handbridge.sim.grasp import GraspConfig, GraspController
from handbridge.sim.pick import PickScorer, PickSummary
from handbridge.sim.quality import (
    NO_CLOSURE,
    GraspQuality,
    MergedContacts,
    contact_wrenches,
    grasp_quality,
    merge_contacts,
    wrench_space_quality,
)
from handbridge.sim.scenes import SCENES, SceneInfo, load_scene, scenes_dir
from handbridge.sim.simulation import ROBOT_PREFIX, HandSimulation
from handbridge.sim.state import SimState

__all__ = [
    "BASE_MODES",
    "MAX_TIMESTEP",
    "NO_CLOSURE",
    "ROBOT_PREFIX",
    "SCENES",
    "EpsilonSearch",
    "FloatingBaseConfig",
    "GraspConfig",
    "GraspController",
    "GraspQuality",
    "HandSimulation",
    "MergedContacts",
    "PickScorer",
    "PickSummary",
    "SceneInfo",
    "SimConfig",
    "SimState",
    "contact_wrenches",
    "epsilon_search",
    "grasp_quality",
    "load_scene",
    "merge_contacts",
    "mount_from_pose",
    "scenes_dir",
    "undriven_joints",
    "wrench_space_quality",
]
