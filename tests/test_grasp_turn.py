"""The grasp keeps its turn: while a grasp lasts, the floating base's target keeps the
orientation it had when the grasp began, turned about the palm (the tracked wrist tilts
by up to 6 deg as the fingers curl round an object)."""

from __future__ import annotations

import mujoco
import numpy as np
from test_sim_grasp import _angles, _command
from test_sim_grasp import rig as allegro_in_a_cylinder

from handbridge.sim.grasp import GraspConfig, GraspController

rig = allegro_in_a_cylinder  # the fixture of test_sim_grasp: config, robot, simulation


def _turned(angle: float, at: np.ndarray) -> np.ndarray:
    """(4, 4) a root pose at ``at`` [m] turned by ``angle`` [rad] about the world x axis."""
    c, s = np.cos(angle), np.sin(angle)
    pose = np.eye(4)
    pose[:3, :3] = ((1, 0, 0), (0, c, -s), (0, s, c))
    pose[:3, 3] = at
    return pose


def _palm_point(grasp: GraspController, target: np.ndarray) -> np.ndarray:
    """Where ``target`` puts the palm body (its offset from the root measured now)."""
    sim = grasp.simulation
    root = grasp.simulation.base_pose()
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, root[3:])
    palm_in_root = rot.reshape(3, 3).T @ (sim.data.xpos[grasp._palm] - root[:3])
    return target[:3, :3] @ palm_in_root + target[:3, 3]


def test_a_grasp_keeps_the_turn_it_began_with_about_the_palm_until_released(rig):
    config, robot, sim = rig
    grasp = GraspController(sim, config, tuple(robot.joint_names))
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q_half = q_open + 0.3 * (hi - q_open)
    at = np.array([0.3, 0.3, 0.9])
    t, began = 0.0, None
    for k in range(16):  # the human closes over 0.5 s while the tracked wrist tilts
        c = k / 15
        out = grasp.adjust(_command(robot, q_open + c * (q_half - q_open), k), _angles(c), t)
        target = _turned(0.004 * k, at)
        moved = grasp.base_target(target)
        if began is None and grasp._grasping():
            began = target[:3, :3].copy()
        if began is None:
            np.testing.assert_array_equal(moved, target)  # no grasp: the wrist as it is
        else:
            np.testing.assert_allclose(moved[:3, :3], began, atol=1e-12)
            np.testing.assert_allclose(
                _palm_point(grasp, moved), _palm_point(grasp, target), atol=1e-9
            )
        sim.step(out)
        t += 1 / 30
    assert began is not None and set(grasp.engaged) == set(config.fingers)
    tilted = _turned(0.1, at)  # 6 deg
    moved = grasp.base_target(tilted)
    np.testing.assert_allclose(moved[:3, :3], began, atol=1e-12)
    np.testing.assert_allclose(_palm_point(grasp, moved), _palm_point(grasp, tilted), atol=1e-9)
    for k in range(30):  # the human opens: released, the wrist as it is again
        out = grasp.adjust(_command(robot, q_open, 16 + k), _angles(0.0), t)
        sim.step(out)
        t += 1 / 30
    assert grasp.engaged == ()
    np.testing.assert_array_equal(grasp.base_target(tilted), tilted)


def test_without_hold_turn_the_grasp_leaves_the_wrist_turn_alone(rig):
    config, robot, sim = rig
    grasp = GraspController(
        sim, config, tuple(robot.joint_names), settings=GraspConfig(hold_turn=False)
    )
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q_half = q_open + 0.3 * (hi - q_open)
    for k in range(16):
        c = k / 15
        out = grasp.adjust(_command(robot, q_open + c * (q_half - q_open), k), _angles(c), k / 30)
        sim.step(out)
    assert grasp._grasping()
    tilted = _turned(0.1, np.array([0.3, 0.3, 0.9]))
    np.testing.assert_array_equal(grasp.base_target(tilted), tilted)
