"""A finger's servo pushes the object it touches with a bounded force
(`handbridge.sim.force_limit`), and opens freely."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.sim import HandSimulation, SimConfig

# A heavy ball, no gravity: a finger closing on it meets a fixed obstacle.
_SCENE = """<mujoco model="ball">
  <option timestep="0.002" gravity="0 0 0"/>
  <worldbody>
    <site name="hand_mount" pos="0 0 0.6"/>
    <body name="object" pos="1 1 1">
      <freejoint/>
      <geom name="ball" type="sphere" size="0.04" mass="1000" friction="1 0.005 0.0001"
            solref="0.004 1" condim="4" priority="1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _leap():
    require_menagerie()
    from handbridge.retarget.registry import config_for

    config = config_for("leap", "right")
    return config, config.build_robot()


def _tip(sim: HandSimulation, site: str, targets: dict[str, float]) -> np.ndarray:
    """[m] the tip site's world position with the robot's joints at ``targets``."""
    import mujoco

    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.data.qpos
    for name, q in targets.items():
        d.qpos[m.joint("robot/" + name).qposadr[0]] = q
    mujoco.mj_forward(m, d)
    return d.site_xpos[m.site("robot/" + site).id].copy()


def _normal_force(sim: HandSimulation) -> float:
    """[N] the robot's normal force on the object now, summed over the contacts."""
    c = sim.contacts()
    return float(np.sum(np.einsum("ki,ki->k", c["forces"], c["normals"])))


def _press(tmp_path, finger_force):
    """The index finger closes on the ball (its MCP target ramps to 1.8 rad, 1.3 past the
    touch) for 2 s: (the normal force on the ball over the last 10 frames [N], the sim)."""
    config, robot = _leap()
    scene = tmp_path / "ball.xml"
    scene.write_text(_SCENE)
    probe = HandSimulation(robot, scene, SimConfig(base="fixed"))
    site = config.tip_sites[list(config.fingers).index("index")]
    touch = _tip(probe, site, {"if_mcp": 0.5})
    ahead = _tip(probe, site, {"if_mcp": 0.6})
    u = (ahead - touch) / np.linalg.norm(ahead - touch)
    pose = (*(touch + 0.04 * u), 1.0, 0.0, 0.0, 0.0)
    sim = HandSimulation(
        robot,
        scene,
        SimConfig(base="fixed", object_pose=pose, finger_force=finger_force, touch_speed=None),
    )
    forces = []
    for k in range(60):
        sim.step({"if_mcp": min(1.8, 0.2 + 0.1 * k)})
        forces.append(_normal_force(sim))
    return np.array(forces[-10:]), sim


def test_a_servo_closing_into_the_object_presses_it_with_about_finger_force(tmp_path):
    # LEAP's kp 3 N m/rad, its target 1.3 rad past the touch, its lever ~0.1 m: some 30 N
    # without a limit.
    free, _ = _press(tmp_path, None)
    limited, sim = _press(tmp_path, 8.0)
    assert free.min() > 10.0 and free.mean() > 15.0
    assert np.all((limited > 4.0) & (limited < 8.0 * 1.25))
    assert sim.penetrations()["robot_object"] < 1e-3


def test_a_finger_pressing_the_object_opens_freely_and_the_ranges_come_back(tmp_path):
    _, sim = _press(tmp_path, 8.0)
    m = sim.model
    act = m.actuator("robot/if_mcp_act").id
    assert m.actuator_forcelimited[act] == 1  # narrowed while it touches
    for _ in range(10):
        sim.step({"if_mcp": 0.0})
    q = float(sim.data.qpos[m.joint("robot/if_mcp").qposadr[0]])
    assert q < 0.2  # back open, as fast as the servo goes
    assert sim.penetrations()["robot_object"] == 0.0
    assert m.actuator_forcelimited[act] == 0  # LEAP's own: unlimited


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "8"])
def test_a_bad_finger_force_is_refused_naming_it(bad):
    with pytest.raises(SimulationError, match="finger_force"):
        SimConfig(finger_force=bad)
