"""A robot link that meets the object fast loses the approach speed above
`SimConfig.touch_speed` in a plastic impact (`handbridge.sim.touch_speed`)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from handbridge.errors import SimulationError
from handbridge.sim import SimConfig
from handbridge.sim.touch_speed import TouchSpeedLimit
from tests.test_sim_force_limit import _SCENE as _BALL

# A 20 g "fingertip" on a slide along x meets a free 100 g ball, no gravity; the ball's
# contacts are MuJoCo's soft 4 ms ones, as the pick scenes' objects.
_SCENE = """<mujoco>
  <option timestep="0.001" gravity="0 0 0"/>
  <worldbody>
    <body name="tip" pos="0 0 0">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom name="tip" type="sphere" size="0.008" mass="0.02"/>
    </body>
    <body name="ball" pos="0.0482 0 0">
      <freejoint/>
      <geom name="ball" type="sphere" size="0.04" mass="0.1" solref="0.004 1" priority="1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _scene():
    m = mujoco.MjModel.from_xml_string(_SCENE)
    d = mujoco.MjData(m)
    robot = np.zeros(m.ngeom, bool)
    robot[m.geom("tip").id] = True
    obj = np.zeros(m.ngeom, bool)
    obj[m.geom("ball").id] = True
    return m, d, robot, obj


def _hit(speed: float | None, v0: float = 0.5) -> tuple[float, float]:
    """The tip hits the resting ball at ``v0`` [m/s]: (its deepest overlap [m], the tip's
    and ball's x momentum at the end [kg m/s])."""
    m, d, robot, obj = _scene()
    limit = None if speed is None else TouchSpeedLimit(m, robot, obj, speed)
    d.qvel[0] = v0
    deepest = 0.0
    for _ in range(60):
        if limit is not None:
            limit.step(d)
        else:
            mujoco.mj_step(m, d)
        if d.ncon:
            deepest = max(deepest, -float(np.min(d.contact.dist[: d.ncon])))
    momentum = 0.02 * d.qvel[0] + 0.1 * d.qvel[1]
    return deepest, float(momentum)


def test_a_fast_touch_sinks_less_when_its_approach_speed_is_arrested():
    free, _ = _hit(None)
    arrested, _ = _hit(0.1)
    assert free > 0.6e-3  # 0.5 m/s into a 4 ms contact
    assert arrested < 0.6 * free


def test_the_arrest_is_an_impulse_between_robot_and_object_conserving_momentum():
    # Along the slide nothing else pushes: the tip's and ball's momentum stays 0.02 x 0.5.
    _, free = _hit(None)
    _, arrested = _hit(0.1)
    assert free == pytest.approx(0.01, rel=1e-3)
    assert arrested == pytest.approx(0.01, rel=1e-3)


def test_an_arrested_contact_keeps_exactly_the_allowed_approach_speed():
    m, d, robot, obj = _scene()
    limit = TouchSpeedLimit(m, robot, obj, 0.1)
    d.qvel[0] = 0.5
    while not d.ncon:
        mujoco.mj_step(m, d)
    assert limit.apply(d) == 1
    assert d.qvel[0] - d.qvel[1] == pytest.approx(0.1, abs=1e-9)
    assert limit.apply(d) == 0  # now slow enough: left alone


def test_a_slow_or_separating_contact_is_left_alone():
    for v0 in (0.05, -0.2):
        m, d, robot, obj = _scene()
        limit = TouchSpeedLimit(m, robot, obj, 0.1)
        d.qpos[0] = 0.0007  # overlapping by 0.5 mm
        d.qvel[0] = v0
        mujoco.mj_forward(m, d)
        before = d.qvel.copy()
        assert limit.apply(d) == 0
        np.testing.assert_array_equal(d.qvel, before)


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), True, "0.1"])
def test_a_bad_touch_speed_is_refused_naming_it(bad):
    with pytest.raises(SimulationError, match="touch_speed"):
        SimConfig(touch_speed=bad)


def test_a_leap_finger_snapping_onto_the_object_sinks_less_with_a_touch_speed(tmp_path):
    # The index MCP's target jumps 1.3 rad past the touch: the tip arrives fast.
    from conftest import require_menagerie

    require_menagerie()
    from handbridge.retarget.registry import config_for
    from handbridge.sim import HandSimulation

    config = config_for("leap", "right")
    robot = config.build_robot()
    scene = tmp_path / "ball.xml"
    scene.write_text(_BALL)
    probe = HandSimulation(robot, scene, SimConfig(base="fixed"))
    site = probe.model.site("robot/" + config.tip_sites[list(config.fingers).index("index")]).id
    tips = []
    for q in (0.5, 0.6):
        d = mujoco.MjData(probe.model)
        d.qpos[probe.model.joint("robot/if_mcp").qposadr[0]] = q
        mujoco.mj_forward(probe.model, d)
        tips.append(d.site_xpos[site].copy())
    u = (tips[1] - tips[0]) / np.linalg.norm(tips[1] - tips[0])
    pose = (*(tips[0] + 0.04 * u), 1.0, 0.0, 0.0, 0.0)
    deepest = {}
    for speed in (None, 0.15):
        cfg = SimConfig(base="fixed", object_pose=pose, finger_force=8.0, touch_speed=speed)
        sim = HandSimulation(robot, scene, cfg)
        worst = 0.0
        for _ in range(20):
            sim.step({"if_mcp": 1.8})
            worst = max(worst, sim.penetrations()["robot_object"])
        deepest[speed] = worst
    assert deepest[None] > 0.6e-3
    assert deepest[0.15] < 0.75 * deepest[None]
