"""Shorter physics steps near the object (`handbridge.sim.refine`)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.sim import HandSimulation, SimConfig
from handbridge.sim.refine import RefineConfig


@pytest.fixture(scope="module")
def allegro():
    require_menagerie()
    from handbridge.retarget import RobotHand

    return RobotHand.load("wonik_allegro", "right")


def _tip(sim: HandSimulation) -> np.ndarray:
    """The world position of the robot's lowest collision geom (a fingertip)."""
    m, d = sim.model, sim.data
    ids = [g for g in np.flatnonzero(sim.robot_geoms) if m.geom_contype[g] or m.geom_conaffinity[g]]
    return d.geom_xpos[min(ids, key=lambda g: d.geom_xpos[g, 2])].copy()


def test_a_frame_near_the_object_runs_at_half_the_step(allegro):
    far = HandSimulation(allegro, "cube")  # the cube on the table, the hand 20 cm above
    tip = _tip(far)
    # The cube's top face 5 mm below the fingertip (its body frame is its bottom face).
    pose = (tip[0], tip[1], tip[2] - 0.055, 1.0, 0.0, 0.0, 0.0)
    near = HandSimulation(allegro, "cube", SimConfig(object_pose=pose))
    for sim in (far, near):
        sim.step()
    assert far.model.opt.timestep == pytest.approx(0.002)
    assert near.model.opt.timestep == pytest.approx(0.001)
    # Same simulated time per frame either way.
    assert near.data.time == pytest.approx(far.data.time)
    assert far.data.time == pytest.approx(far.config.substeps * 0.002)


def test_refinement_can_be_turned_off(allegro):
    tip = _tip(HandSimulation(allegro, "cube"))
    pose = (tip[0], tip[1], tip[2] - 0.055, 1.0, 0.0, 0.0, 0.0)
    sim = HandSimulation(allegro, "cube", SimConfig(object_pose=pose, refine=RefineConfig(near=1)))
    sim.step()
    assert sim.model.opt.timestep == pytest.approx(0.002)


def test_bad_refine_settings_raise():
    with pytest.raises(SimulationError, match="near must be an int >= 1; got 0"):
        RefineConfig(near=0)
    with pytest.raises(SimulationError, match=r"distance must be >= 0 \[m\]; got -0.01"):
        RefineConfig(distance=-0.01)
    with pytest.raises(SimulationError, match="refine must be a RefineConfig; got int"):
        SimConfig(refine=2)  # type: ignore[arg-type]


def test_a_forearm_whose_bounding_sphere_reaches_the_object_does_not_split_the_steps():
    # Shadow at its mount 20 cm above the table, the cylinder standing 5 cm behind its
    # forearm: the forearm mesh's bounding sphere (14 cm) overlaps the cylinder's by 8 mm,
    # the two are 24 mm apart, and their bounding boxes clear.
    require_menagerie()
    from handbridge.retarget import RobotHand

    pose = (-0.05, 0.0, 0.46, 1.0, 0.0, 0.0, 0.0)
    sim = HandSimulation(
        RobotHand.load("shadow_hand", "right"), "cylinder", SimConfig(object_pose=pose)
    )
    sim.step()
    assert sim.model.opt.timestep == pytest.approx(0.002)
