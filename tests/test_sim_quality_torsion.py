"""The grasp quality counts the torsional friction MuJoCo simulates (condim 4 contacts):
per-contact torsion in the wrench space, carried through merging, and a two-contact pinch
that MuJoCo holds against a twist about its contact line is in force closure."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.sim import HandSimulation, SimConfig
from handbridge.sim.quality import contact_wrenches, grasp_quality, merge_contacts


def test_per_contact_torsion_gives_each_contact_its_own_spin_wrenches(rng):
    p = rng.normal(scale=0.03, size=(4, 3))
    n = rng.normal(size=(4, 3))
    tor = np.array([0.0, 0.002, 0.005, 0.0])
    got = contact_wrenches(p, n, 0.7, np.zeros(3), 0.04, edges=6, torsion=tor).reshape(4, 8, 6)
    for i, t in enumerate(tor):
        one = contact_wrenches(p[i : i + 1], n[i : i + 1], 0.7, np.zeros(3), 0.04, 6, t)
        np.testing.assert_allclose(got[i, : len(one)], one, atol=1e-15)
        if t == 0:  # a hard contact's spin rows: its normal force alone, inside its cone
            np.testing.assert_array_equal(got[i, 6], got[i, 7])
    with pytest.raises(SimulationError, match="torsion"):
        contact_wrenches(p, n, 0.7, np.zeros(3), 0.04, torsion=[0.1, 0.2])
    with pytest.raises(SimulationError, match="torsion"):
        contact_wrenches(p, n, 0.7, np.zeros(3), 0.04, torsion=-0.001)


def test_merging_averages_the_torsion_of_a_patch():
    pts = [[0, 0, 0], [0.001, 0, 0], [0.05, 0, 0]]
    nrm = [[0, 0, 1]] * 3
    m = merge_contacts(pts, nrm, 1.0, [0, 0, 0], 0.005, torsion=[0.004, 0.006, 0.0])
    np.testing.assert_allclose(m.torsion, [0.005, 0.0])
    np.testing.assert_array_equal(m.counts, [2, 1])


def test_a_two_contact_pinch_that_mujoco_holds_against_a_twist_is_in_force_closure():
    require_menagerie()
    from handbridge.retarget import RobotHand

    allegro = RobotHand.load("wonik_allegro", "right")
    # A ball on the upturned palm, pressed down by the middle fingertip: two contacts.
    closed = {"mfj0": 0.0, "mfj1": 1.2, "mfj2": 1.2, "mfj3": 1.0}
    turned = []
    for twist in (0.5, 3.0):
        on_palm = SimConfig(object_pose=(-0.05, 0.01, 0.646, 1, 0, 0, 0))
        sim = HandSimulation(allegro, "sphere", on_palm)
        for i in range(45):
            state = sim.step({k: min(1.0, i / 30) * v for k, v in closed.items()})
        assert set(state.contact_bodies) == {"palm", "mf_tip"}
        c = sim.contacts()
        # The objects' geoms are condim 4: MuJoCo resists a twist about each normal up to
        # 0.005 m times its normal force, and the quality counts it.
        np.testing.assert_allclose(c["torsion"], 0.005)
        assert state.force_closure and state.grasp_epsilon > 0.02
        hard = merge_contacts(c["positions"], c["normals"], c["friction"], [0, 1], 0.005)
        center = sim.data.xipos[sim.model.body("object/object").id]
        # Two hard point contacts cannot resist a torque about the line through them.
        assert not grasp_quality(hard.points, hard.normals, hard.mu, center).force_closure
        axis = c["positions"][0] - c["positions"][1]
        axis /= np.linalg.norm(axis)
        normal_force = np.abs(np.einsum("ij,ij->i", c["forces"], c["normals"]))
        capacity = float(np.sum(c["torsion"] * normal_force))
        q0 = state.object_pose[3:].copy()
        sim.data.xfrc_applied[sim.model.body("object/object").id, 3:] = twist * capacity * axis
        for _ in range(15):
            state = sim.step(closed)
        turned.append(np.degrees(2 * np.arccos(min(1.0, abs(float(q0 @ state.object_pose[3:]))))))
    # Half the torsional capacity: the pinch holds (the measure was right to call it
    # closure); three times it: the ball spins away (torsion is what held it).
    assert turned[0] < 5.0
    assert turned[1] > 30.0
