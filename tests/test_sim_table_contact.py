"""The table top's contact governs the robot's contacts with it: a hand pressed on the
table sinks no deeper than the 1 mm contact margin."""

from __future__ import annotations

import numpy as np
from conftest import require_menagerie

from handbridge.sim import HandSimulation, SimConfig
from handbridge.sim.base import matrix_from_pose7


def test_a_hand_pressed_on_the_table_sinks_less_than_a_millimetre():
    require_menagerie()
    from handbridge.retarget import RobotHand

    hand = RobotHand.load("wonik_allegro", "right")
    sim = HandSimulation(hand, "table", SimConfig(base="floating", quality=False))
    goal = matrix_from_pose7(sim.base_pose())
    goal[:3, :3] = np.diag([-1.0, 1.0, -1.0])  # palm down
    goal[2, 3] = 0.46
    for _ in range(20):
        sim.set_base_target(goal)
        sim.step()
    goal[2, 3] = 0.40  # the root at the table top: the weld presses with about 10 N
    deepest = 0.0
    for _ in range(30):
        sim.set_base_target(goal)
        sim.step()
        deepest = max(deepest, sim.penetrations()["robot_scene"])
    assert sim.penetrations()["robot_touching"] == 1.0
    assert deepest < 1e-3  # 4.2 mm when the robot's own 20 ms contact was mixed in
