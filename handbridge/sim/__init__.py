"""Simulation: the robot hand in MuJoCo tracking retargeted commands, and grasp quality.

`HandSimulation` attaches a `handbridge.retarget.RobotHand` into a scene from ``scenes/``
(`SCENES`), drives its position actuators by joint name and reports a `SimState` per frame
with the robot-object contacts and GraspIt's epsilon and volume qualities
(`grasp_quality`).
"""

from handbridge.sim.quality import (
    NO_CLOSURE,
    GraspQuality,
    contact_wrenches,
    grasp_quality,
    wrench_space_quality,
)
from handbridge.sim.scenes import SCENES, SceneInfo, load_scene, scenes_dir
from handbridge.sim.simulation import (
    MAX_TIMESTEP,
    ROBOT_PREFIX,
    HandSimulation,
    SimConfig,
    mount_from_pose,
    undriven_joints,
)
from handbridge.sim.state import SimState

__all__ = [
    "MAX_TIMESTEP",
    "NO_CLOSURE",
    "ROBOT_PREFIX",
    "SCENES",
    "GraspQuality",
    "HandSimulation",
    "SceneInfo",
    "SimConfig",
    "SimState",
    "contact_wrenches",
    "grasp_quality",
    "load_scene",
    "mount_from_pose",
    "scenes_dir",
    "undriven_joints",
    "wrench_space_quality",
]
