"""HandSimulation: name-based actuator mapping, tracking, contacts, grasp quality, errors."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.sim import MAX_TIMESTEP, HandSimulation, SimConfig, grasp_quality

S = math.sqrt(0.5)
LYING_ALONG_Y = (S, -S, 0.0, 0.0)  # quaternion turning the cylinder's axis from z to y


def command(robot: str, joint_names: tuple[str, ...], q: np.ndarray, index: int = 0):
    """A `RobotCommand` as a retargeter would send it."""
    from handbridge.retarget.command import RobotCommand

    return RobotCommand(robot, tuple(joint_names), q, np.zeros(4), math.inf, True, index=index)


def load(name: str, side: str = "right"):
    require_menagerie()
    from handbridge.retarget import RobotHand

    return RobotHand.load(name, side)


def random_targets(sim: HandSimulation, rng: np.random.Generator) -> np.ndarray:
    """A random pose inside the limits whose geoms do not touch (retargeting guarantees
    collision-free commands; a colliding target cannot be tracked by any controller)."""
    import mujoco

    lo, hi = sim.limits[:, 0], sim.limits[:, 1]
    m, d = sim.model, mujoco.MjData(sim.model)
    for _ in range(200):
        q = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=len(lo))
        d.qpos[:] = m.qpos0
        d.qpos[m.jnt_qposadr[[m.joint("robot/" + n).id for n in sim.joint_names]]] = q
        mujoco.mj_forward(m, d)
        if not np.any(d.contact.dist[: d.ncon] < 0.002):
            return q
    raise AssertionError("no collision-free random pose found")


@pytest.fixture(scope="module")
def allegro():
    return load("wonik_allegro")


def test_physics_runs_at_500_hz_or_more(allegro):
    sim = HandSimulation(allegro, "empty")
    assert sim.model.opt.timestep <= MAX_TIMESTEP == 0.002
    state = sim.step()
    assert state.time == pytest.approx(sim.config.substeps * sim.model.opt.timestep)
    assert sim.config.substeps * 0.002 == pytest.approx(1 / 30, abs=0.001)
    with pytest.raises(SimulationError, match="500 Hz"):
        SimConfig(timestep=0.005)


def test_allegro_tracks_a_commanded_pose_within_degrees_in_under_a_second(allegro, rng):
    sim = HandSimulation(allegro, "empty")
    for _ in range(3):
        q = random_targets(sim, rng)
        cmd = command("wonik_allegro", sim.joint_names, q)
        sim.step(cmd)
        for _ in range(int(0.8 / sim.config.frame_time)):
            state = sim.step()
        err = np.degrees(np.abs(state.qpos - q))
        assert err.max() < 3.0, dict(zip(sim.joint_names, err.round(2), strict=True))
        np.testing.assert_array_equal(state.targets, q)


def test_shadow_tendon_actuators_take_j1_plus_j2_and_track(rng):
    robot = load("shadow_hand")
    sim = HandSimulation(robot, "empty")
    q = random_targets(sim, rng)
    sim.step(dict(zip(sim.joint_names, q, strict=True)))
    m, d = sim.model, sim.data
    idx = {n: i for i, n in enumerate(sim.joint_names)}
    for f in ("FF", "MF", "RF", "LF"):
        a = m.actuator(f"robot/rh_A_{f}J0").id
        want = np.clip(q[idx[f"rh_{f}J1"]] + q[idx[f"rh_{f}J2"]], *m.actuator_ctrlrange[a])
        assert d.ctrl[a] == pytest.approx(want, abs=1e-12)
    a = m.actuator("robot/rh_A_THJ2").id
    assert d.ctrl[a] == pytest.approx(q[idx["rh_THJ2"]], abs=1e-12)
    for _ in range(int(0.8 / sim.config.frame_time)):
        state = sim.step()
    # Every actuated coordinate (a joint, or J1 + J2 of a coupled finger) is tracked; the
    # split between J1 and J2 is left to the model's passive dynamics, as on the real hand.
    qpos = state.qpos
    for f in ("FF", "MF", "RF", "LF"):
        got = qpos[idx[f"rh_{f}J1"]] + qpos[idx[f"rh_{f}J2"]]
        a = m.actuator(f"robot/rh_A_{f}J0").id
        want = np.clip(q[idx[f"rh_{f}J1"]] + q[idx[f"rh_{f}J2"]], *m.actuator_ctrlrange[a])
        assert math.degrees(abs(got - want)) < 3.0, f
    single = [n for n in sim.joint_names if not n.endswith(("J1", "J2")) or "TH" in n]
    err = np.degrees(np.abs([qpos[idx[n]] - q[idx[n]] for n in single]))
    assert err.max() < 3.0, dict(zip(single, err.round(2), strict=True))


def test_left_allegro_maps_by_name_not_by_index():
    # In the Menagerie left Allegro hand, qpos order differs from actuator order.
    robot = load("wonik_allegro", "left")
    assert robot.model.actuator_trnid[0, 0] != 0  # the premise: actuator 0 is not joint 0
    sim = HandSimulation(robot, "empty")
    state = sim.step({"ffj1": 1.0, "rfj1": 0.2})
    for _ in range(20):
        state = sim.step()
    assert state.joint("ffj1") == pytest.approx(1.0, abs=0.05)
    assert state.joint("rfj1") == pytest.approx(0.2, abs=0.05)
    assert state.joint("mfj1") == pytest.approx(0.0, abs=0.05)  # never commanded: held


def test_bad_commands_raise_clear_errors(allegro):
    sim = HandSimulation(allegro, "empty")
    with pytest.raises(SimulationError, match=r"for robot 'shadow_hand'.*'wonik_allegro'"):
        sim.step(command("shadow_hand", ("ffj0",), np.zeros(1)))
    # Retarget config names are recognised: the right config, not the left or another robot.
    assert sim.step(command("allegro_right", ("ffj1",), np.ones(1), index=41)).index == 41
    for other in ("allegro_left", "shadow_right"):
        with pytest.raises(SimulationError, match=rf"for robot '{other}'.*accepted names"):
            sim.step(command(other, ("ffj0",), np.zeros(1)))
    named = HandSimulation(allegro, "empty", robot_name="my_allegro")
    named.step(command("my_allegro", ("ffj0",), np.zeros(1)))
    with pytest.raises(SimulationError, match=r"does not have: 'rh_FFJ3'; valid: ffj0, ffj1"):
        sim.step(command("wonik_allegro", ("ffj0", "rh_FFJ3"), np.zeros(2)))
    with pytest.raises(SimulationError, match="2 targets for 1 joint names"):
        # (RobotCommand itself refuses this; the sim checks any command-like object.)
        sim.step(SimpleNamespace(robot="wonik_allegro", joint_names=("ffj0",), q=np.zeros(2)))
    with pytest.raises(SimulationError, match="non-finite joint targets for 'ffj1'"):
        sim.step({"ffj0": 0.0, "ffj1": math.nan})
    with pytest.raises(SimulationError, match=r"unknown scene 'moon'; valid: .*'cube'"):
        HandSimulation(allegro, "moon")
    with pytest.raises(SimulationError, match="mount must be a finite"):
        SimConfig(mount=np.eye(3))


def test_contact_forces_hold_up_an_object_resting_on_the_palm(allegro):
    # A cube resting on the upturned palm: the palm's contact forces on it sum to its
    # weight, pointing up, and the normals point into the object (up).
    sim = HandSimulation(allegro, "cube", SimConfig(object_pose=(-0.05, 0.01, 0.637, 1, 0, 0, 0)))
    for _ in range(15):
        state = sim.step()
    assert state.num_contacts >= 3
    assert set(state.contact_bodies) == {"palm"}
    weight = sim.model.body("object/object").subtreemass[0] * 9.81
    np.testing.assert_allclose(state.contact_forces.sum(axis=0), [0, 0, weight], atol=0.02 * weight)
    assert np.all(state.contact_normals[:, 2] > 0.99)
    np.testing.assert_allclose(state.contact_positions[:, 2], 0.611, atol=0.002)
    # Four coplanar contacts pushing up cannot resist a lift: no force closure.
    assert not state.force_closure and state.grasp_epsilon == 0.0


def test_scripted_closing_around_a_cylinder_reaches_force_closure(allegro):
    sim = HandSimulation(
        allegro, "cylinder", SimConfig(object_pose=(-0.02, 0, 0.6 + 0.011 + 0.032, *LYING_ALONG_Y))
    )
    closed = {"thj0": 1.4, "thj1": 0.6, "thj2": 0.8, "thj3": 0.8}
    for f in ("ff", "mf", "rf"):
        closed |= {f + "j0": 0.0, f + "j1": 1.2, f + "j2": 1.2, f + "j3": 1.0}
    for i in range(40):
        state = sim.step({k: min(1.0, i / 30) * v for k, v in closed.items()})
    assert {"palm", "ff_tip", "mf_tip", "rf_tip"} <= set(state.contact_bodies)
    assert state.force_closure
    assert state.grasp_epsilon > 0.05
    # Per frame the volume is not computed (it needs the full hull); on request it is,
    # and the hull's epsilon equals the per-frame (expanding polytope) one.
    assert math.isnan(state.grasp_volume)
    full = sim.grasp_quality()
    assert full.volume > 0
    assert full.epsilon == pytest.approx(state.grasp_epsilon, rel=1e-9)
    # The same contacts, unmerged, give a positive epsilon too.
    raw = grasp_quality(
        state.contact_positions,
        state.contact_normals,
        1.0,
        sim.data.xipos[sim.model.body("object/object").id],
        sim.object_radius,
    )
    assert raw.force_closure


def test_quality_can_be_switched_off(allegro):
    sim = HandSimulation(allegro, "sphere", SimConfig(quality=False))
    state = sim.step()
    assert math.isnan(state.grasp_epsilon) and not state.force_closure
    assert state.object_pose.shape == (7,)


def test_volume_per_frame_when_asked(allegro):
    s = math.sqrt(0.5)
    pose = (-0.02, 0, 0.643, s, -s, 0.0, 0.0)
    closed = {"thj0": 1.4, "thj1": 0.6, "thj2": 0.8, "thj3": 0.8}
    for f in ("ff", "mf", "rf"):
        closed |= {f + "j0": 0.0, f + "j1": 1.2, f + "j2": 1.2, f + "j3": 1.0}
    sims = [
        HandSimulation(allegro, "cylinder", SimConfig(object_pose=pose, volume=v))
        for v in (False, True)
    ]
    for i in range(40):
        fast, full = (
            sim.step({k: min(1.0, i / 30) * v for k, v in closed.items()}) for sim in sims
        )
    assert full.force_closure and fast.force_closure
    assert full.grasp_volume > 0 and math.isnan(fast.grasp_volume)
    assert full.grasp_epsilon == pytest.approx(fast.grasp_epsilon, rel=1e-9)


def test_render_offscreen(allegro):
    with HandSimulation(allegro, "cube") as sim:
        img = sim.render(160, 120)
        assert img.shape == (120, 160, 3) and img.dtype == np.uint8
        assert img.std() > 5  # not a blank frame
        assert sim.render(160, 120, camera="front").shape == (120, 160, 3)
        with pytest.raises(
            SimulationError, match=r"unknown camera 'back'; valid: 'front', 'side', 'top'"
        ):
            sim.render(160, 120, camera="back")


@pytest.mark.parametrize(
    ("name", "side"),
    [
        ("wonik_allegro", "right"),
        ("wonik_allegro", "left"),
        ("shadow_hand", "right"),
        ("shadow_hand", "left"),
        ("leap_hand", "right"),
    ],
)
def test_every_hand_builds_and_steps_in_every_scene(name, side):
    from handbridge.sim import SCENES

    robot = load(name, side)
    for scene in SCENES:
        sim = HandSimulation(robot, scene, SimConfig(quality=False))
        assert sim.joint_names == robot.joint_names
        state = sim.step(dict(zip(sim.joint_names, sim.limits.mean(axis=1), strict=True)))
        assert np.all(np.isfinite(state.qpos))
        assert state.object_pose.shape == ((7,) if SCENES[scene].object_file else (0,))


FINGER_NO_ACTUATORS = """
<mujoco model="finger">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base">
      <geom type="box" size="0.02 0.02 0.01" mass="0.1"/>
      <body name="proximal" pos="0 0 0.01">
        <joint name="mcp" axis="0 1 0" range="-0.2 1.5"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" mass="0.02"/>
        <body name="distal" pos="0 0 0.04">
          <joint name="dip" axis="0 1 0" range="0 1.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.007" mass="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality><joint joint1="dip" joint2="mcp" polycoef="0 0.5 0 0 0"/></equality>
</mujoco>
"""


def test_joints_without_actuators_get_position_servos(tmp_path):
    # Models imported from URDF have no actuators: each free joint gets a servo; a joint
    # slaved by an equality does not (it follows its master).
    from handbridge.retarget import RobotHand
    from handbridge.sim.actuators import undriven_joints

    path = tmp_path / "finger.xml"
    path.write_text(FINGER_NO_ACTUATORS)
    robot = RobotHand.from_file(path)
    assert undriven_joints(robot.model, robot.joint_names) == ("mcp",)
    sim = HandSimulation(robot, "empty")
    assert sim.model.nu == 1
    sim.step({"mcp": 1.0})
    for _ in range(20):
        state = sim.step()
    assert state.joint("mcp") == pytest.approx(1.0, abs=math.radians(2))
    assert state.joint("dip") == pytest.approx(0.5, abs=math.radians(2))
    assert HandSimulation(robot, "empty", SimConfig(fallback_kp=None)).model.nu == 0
