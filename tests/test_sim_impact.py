"""Shorter steps and stiffer object contacts while the object falls onto the table
(`handbridge.sim.impact`)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.sim import HandSimulation, SimConfig
from handbridge.sim.impact import ImpactConfig


@pytest.fixture(scope="module")
def allegro():
    require_menagerie()
    from handbridge.retarget import RobotHand

    return RobotHand.load("wonik_allegro", "right")


def _tilted(x: float, y: float, z: float, angle: float) -> tuple[float, ...]:
    return (x, y, z, float(np.cos(angle / 2)), float(np.sin(angle / 2)), 0.0, 0.0)


# Drops that sank 1.15-2.88 mm into the table at a frame's end with the 2 ms steps alone.
DROPS = [
    ("cylinder", _tilted(0.1, 0.1, 0.52, 0.6)),  # 6 cm up, tilted
    ("cube", _tilted(0.1, 0.1, 0.50, 0.6)),  # its centre 10 cm up, tilted
    ("mug", _tilted(0.1, 0.1, 0.55, 0.0)),  # 15 cm up, upright
]


@pytest.mark.parametrize(("obj", "pose"), DROPS, ids=[d[0] for d in DROPS])
def test_a_dropped_object_stays_within_the_contact_margin_of_the_table(allegro, obj, pose):
    sim = HandSimulation(allegro, obj, SimConfig(object_pose=pose))
    solref = sim.model.geom_solref[sim.object_geoms].copy()
    deepest = 0.0
    for _ in range(25):
        sim.step()
        deepest = max(deepest, sim.penetrations()["object_scene"])
        # The object's own contact time constant is back after every frame.
        np.testing.assert_array_equal(sim.model.geom_solref[sim.object_geoms], solref)
    assert deepest < sim.config.contact_margin
    z = sim.state().object_pose[2]
    assert z < pose[2] - 0.03  # it did fall


# Upright drops from rest that reach the table within one frame of their last unsplit one,
# once gravity's pull over the frame is counted: 1.03, 1.20 and 2.39 mm deep when the frame's
# reach was taken from the speed at its start alone.
AT_REST = [("cube", 0.474), ("cube", 0.51), ("sphere", 0.522)]


@pytest.mark.parametrize(("obj", "z"), AT_REST, ids=[f"{o}-{z}" for o, z in AT_REST])
def test_an_object_let_go_at_rest_stays_within_the_contact_margin(allegro, obj, z):
    sim = HandSimulation(allegro, obj, SimConfig(object_pose=(0.1, 0.1, z, 1, 0, 0, 0)))
    deepest = 0.0
    for _ in range(20):
        sim.step()
        deepest = max(deepest, sim.penetrations()["object_scene"])
    assert deepest < sim.config.contact_margin
    assert sim.state().object_pose[2] < z - 0.03  # it did fall


def test_a_resting_object_runs_at_the_configured_step(allegro):
    sim = HandSimulation(allegro, "cube", SimConfig(object_pose=(0.1, 0.1, 0.425, 1, 0, 0, 0)))
    for _ in range(5):
        sim.step()
        assert sim.model.opt.timestep == pytest.approx(sim.config.timestep)


def test_bad_impact_settings_raise():
    with pytest.raises(SimulationError, match=r"step_travel must be >= 0 \[m\]; got -1"):
        ImpactConfig(step_travel=-1)
    with pytest.raises(SimulationError, match="max_split must be an int >= 1; got 0"):
        ImpactConfig(max_split=0)
    with pytest.raises(SimulationError, match="impact must be an ImpactConfig; got int"):
        SimConfig(impact=3)  # type: ignore[arg-type]
