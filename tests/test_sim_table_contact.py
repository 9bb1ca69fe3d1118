"""The robot's contacts with the table are stiff (`handbridge.sim.table_contact`)."""

from __future__ import annotations

import pytest
from conftest import require_menagerie

from handbridge.sim import HandSimulation, SimConfig
from handbridge.sim.base import matrix_from_pose7


def _robot(name: str):
    require_menagerie()
    from handbridge.retarget import RobotHand

    return RobotHand.load(name, "right")


def _pressed_depth(sim: HandSimulation, below: float, frames: int = 30) -> float:
    """[m] the deepest robot-table penetration at frame ends while the floating base's
    target is lowered, and held, ``below`` [m] under the pose where the hand first
    touched the table."""
    target = matrix_from_pose7(sim.base_pose())
    touched_z = None
    for _ in range(200):  # lower the hand 2 mm a frame until it touches the table
        if sim.penetrations()["robot_scene"] > 0:
            touched_z = target[2, 3]
            break
        target[2, 3] -= 0.002
        sim.set_base_target(target)
        sim.step()
    assert touched_z is not None, "the hand never reached the table"
    target[2, 3] = touched_z - below
    sim.set_base_target(target)
    deepest = 0.0
    for _ in range(frames):
        sim.step()
        deepest = max(deepest, sim.penetrations()["robot_scene"])
    return deepest


def test_allegro_pressed_onto_the_table_sinks_a_tenth_of_a_millimetre_at_most():
    # Allegro's geoms carry MuJoCo's 20 ms solref: mixed with the table's 4 ms the contact
    # was 12 ms soft, and this hand pressed 4 cm down sank 0.33 mm (a fingertip in a pick:
    # 1.2 mm at 2-3 N); with two physics steps, 0.04 mm.
    pose = (0.2, 0.2, 0.4, 1.0, 0.0, 0.0, 0.0)  # the cube out of the way
    sim = HandSimulation(_robot("wonik_allegro"), "cube", SimConfig(object_pose=pose))
    assert _pressed_depth(sim, below=0.04) < 1e-4


def test_only_soft_table_contacts_become_pairs_with_mujocos_friction_and_condim():
    for name in ("leap_hand", "shadow_hand"):
        # LEAP's 0.1 ms (raised to two steps) and Shadow's 5 ms against the table's 4 ms:
        # within 1.5x of two physics steps; MuJoCo's own contacts are kept.
        m = HandSimulation(_robot(name), "cube").model
        table = {m.geom("table_top").id, m.geom("table_leg").id}
        assert not {int(g) for g in (*m.pair_geom1, *m.pair_geom2)} & table, name
    sim = HandSimulation(_robot("wonik_allegro"), "cube")
    m = sim.model
    top = m.geom("table_top").id
    rows = [i for i in range(m.npair) if top in (m.pair_geom1[i], m.pair_geom2[i])]
    assert len(rows) == int(sum(sim.robot_geoms & (m.geom_contype | m.geom_conaffinity > 0)))
    for i in rows:
        robot = int(m.pair_geom2[i] if m.pair_geom1[i] == top else m.pair_geom1[i])
        assert sim.robot_geoms[robot]
        slide = max(m.geom_friction[robot, 0], m.geom_friction[top, 0])
        assert m.pair_friction[i, 0] == pytest.approx(slide)
        assert m.pair_dim[i] == max(m.geom_condim[robot], m.geom_condim[top])
        assert m.pair_solref[i, 0] == pytest.approx(2 * sim.config.timestep)
