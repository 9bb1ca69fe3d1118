"""The floating robot base: a soft weld to a mocap target that the hand's root follows."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.sim import HandSimulation, SimConfig, SimState
from handbridge.sim.base import (
    FloatingBaseConfig,
    interpolate,
    matrix_from_pose7,
    pose7_from_matrix,
    pose_error,
)


def load(name: str = "wonik_allegro", side: str = "right"):
    require_menagerie()
    from handbridge.retarget import RobotHand

    return RobotHand.load(name, side)


@pytest.fixture(scope="module")
def allegro():
    return load()


def turned(angle: float, axis: int = 2) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def test_floating_is_the_default_in_object_scenes_only(allegro):
    assert HandSimulation(allegro, "cube").floating
    assert not HandSimulation(allegro, "empty").floating
    assert not HandSimulation(allegro, "table").floating
    assert not HandSimulation(allegro, "cube", SimConfig(base="fixed")).floating
    assert HandSimulation(allegro, "table", SimConfig(base="floating")).floating
    with pytest.raises(SimulationError, match=r"unknown base mode 'loose'; valid: 'auto'"):
        SimConfig(base="loose")  # type: ignore[arg-type]
    with pytest.raises(SimulationError, match="has a fixed base"):
        HandSimulation(allegro, "empty").set_base_target(np.eye(4))


def test_the_root_follows_a_commanded_pose(allegro):
    sim = HandSimulation(allegro, "table", SimConfig(base="floating", quality=False))
    start = matrix_from_pose7(sim.base_pose())
    np.testing.assert_allclose(start[:3, 3], (0, 0, 0.6), atol=1e-9)
    goal = start.copy()
    goal[:3, 3] += (0.08, -0.05, 0.1)
    goal[:3, :3] = turned(0.6) @ turned(0.3, axis=0)
    sim.set_base_target(goal)
    state = sim.step()
    for _ in range(14):  # half a second to settle
        state = sim.step()
    dp, dr = pose_error(state.base_pose, pose7_from_matrix(goal))
    assert dp < 1e-3 and np.degrees(dr) < 0.5
    np.testing.assert_allclose(state.base_target, pose7_from_matrix(goal), atol=1e-9)
    # A moving target (a 10 cm, 1 s sweep at up to 0.2 m/s) is followed within a few mm.
    errors = []
    for k in range(30):
        moving = goal.copy()
        moving[0, 3] += 0.05 * (1 - np.cos(np.pi * (k + 1) / 30))
        sim.set_base_target(moving)
        state = sim.step()
        errors.append(pose_error(state.base_pose, state.base_target)[0])
    assert np.median(errors) < 5e-3 and max(errors) < 8e-3


def test_the_joint_targets_still_track_on_a_floating_base(allegro):
    sim = HandSimulation(allegro, "cube")
    names = sim.joint_names
    q = sim.limits.mean(axis=1)
    for _ in range(20):
        state = sim.step(dict(zip(names, q, strict=True)))
    assert np.max(np.abs(state.qpos - q)) < np.radians(3)


def test_a_target_inside_the_table_does_not_push_the_hand_through_it(allegro):
    # The weld is soft: the contacts between the palm and the table top hold the hand up.
    sim = HandSimulation(allegro, "table", SimConfig(base="floating", quality=False))
    goal = matrix_from_pose7(sim.base_pose())
    goal[:3, :3] = turned(np.pi, axis=1)  # palm down
    goal[2, 3] = 0.46
    for _ in range(20):
        sim.set_base_target(goal)
        sim.step()
    goal[2, 3] = 0.30  # 10 cm below the table top
    for _ in range(30):
        sim.set_base_target(goal)
        sim.step()
    m, d = sim.model, sim.data
    table = m.geom("table_top").id
    depth = [
        -d.contact.dist[i]
        for i in range(d.ncon)
        if table in (d.contact.geom1[i], d.contact.geom2[i])
    ]
    assert depth, "the hand should be resting on the table"
    assert max(depth) < 0.01  # pressed in by the soft contact, never through
    assert sim.base_pose()[2] > 0.38


def test_a_robot_with_a_free_joint_is_refused(tmp_path):
    import mujoco

    from handbridge.errors import RobotModelError
    from handbridge.retarget import RobotHand

    xml = tmp_path / "loose.xml"
    xml.write_text(
        '<mujoco><worldbody><body name="hand"><freejoint name="drift"/>'
        '<geom type="box" size="0.05 0.05 0.01" mass="0.2"/>'
        '<body name="finger" pos="0 0 0.02"><joint name="j" axis="0 1 0" range="0 1"/>'
        '<geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" mass="0.02"/>'
        "</body></body></worldbody></mujoco>"
    )
    # Loading refuses it; so does the simulation when handed such a model directly.
    with pytest.raises(RobotModelError, match="has free or ball joints"):
        RobotHand.from_file(xml)
    spec = mujoco.MjSpec.from_file(str(xml))
    robot = SimpleNamespace(
        name="loose", side="right", spec=spec, model=spec.compile(), joint_names=("j",)
    )
    with pytest.raises(SimulationError, match=r"already has a free joint \('drift'\)"):
        HandSimulation(robot, "cube")  # type: ignore[arg-type]


def test_an_object_pose_needs_a_scene_with_an_object(allegro):
    with pytest.raises(SimulationError, match=r"scene 'table' has no object .* 'cube', 'cylinder'"):
        HandSimulation(allegro, "table", SimConfig(object_pose=(0, 0, 0.45, 1, 0, 0, 0)))


def test_bad_base_poses_and_weld_settings_raise():
    with pytest.raises(SimulationError, match="base timeconst must be > 0"):
        FloatingBaseConfig(timeconst=0.0)
    with pytest.raises(SimulationError, match="base impedance"):
        FloatingBaseConfig(impedance=(0.9, 0.5, 0.001))
    sim = HandSimulation(load(), "sphere")
    with pytest.raises(SimulationError, match="not a rigid transform"):
        sim.set_base_target(np.diag([1.0, 1.0, 2.0, 1.0]))
    with pytest.raises(SimulationError, match=r"finite \(4, 4\)"):
        sim.set_base_target(np.eye(3))


def test_the_state_carries_the_base_pose_and_round_trips(allegro):
    sim = HandSimulation(allegro, "cylinder")
    state = sim.step()
    assert state.base_pose.shape == (7,) and state.base_target.shape == (7,)
    back = SimState.from_record(state.to_record())
    assert back.base_pose.tobytes() == state.base_pose.tobytes()
    fixed = HandSimulation(allegro, "empty").step()
    assert fixed.base_pose.shape == (0,)
    old = fixed.to_record()
    del old["base_pose"], old["base_target"]  # a capture from before the floating base
    assert SimState.from_record(old).base_pose.shape == (0,)


def test_a_robot_command_carries_the_base_pose_to_the_simulation(allegro):
    from handbridge.retarget.command import RobotCommand

    sim = HandSimulation(allegro, "mug")
    goal = matrix_from_pose7(sim.base_pose())
    goal[1, 3] += 0.05
    q = sim.limits.mean(axis=1)
    cmd = RobotCommand("allegro_right", sim.joint_names, q, np.zeros(4), 0.0, True,
                       base_pose=pose7_from_matrix(goal))  # fmt: skip
    assert RobotCommand.from_record(cmd.to_record()).base_pose.tobytes() == (
        cmd.base_pose.tobytes()
    )
    for _ in range(15):
        state = sim.step(cmd)
    np.testing.assert_allclose(state.base_target, cmd.base_pose, atol=1e-12)
    # The fingers moving to mid-range shake the soft weld a little; it settles near.
    assert pose_error(state.base_pose, cmd.base_pose)[0] < 3e-3


def test_interpolation_moves_along_the_shortest_turn():
    a = np.array([0, 0, 0, 1, 0, 0, 0.0])
    b = pose7_from_matrix(np.block([[turned(1.0), np.ones((3, 1))], [np.zeros((1, 3)), 1]]))
    mid = interpolate(a, b, 0.5)
    np.testing.assert_allclose(mid[:3], 0.5)
    assert pose_error(mid, a)[1] == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(interpolate(a, b, 1.0), b, atol=1e-12)
