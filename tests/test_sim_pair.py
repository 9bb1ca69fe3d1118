"""Two robot hands in one scene: floating bases, commands by hand, penetrations."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie, shared_path

from handbridge.errors import SimulationError
from handbridge.retarget.pair import MIRROR, PairRetargeter, facing_wrists, pair_configs
from handbridge.sim import SimConfig
from handbridge.sim.base import matrix_from_pose7
from handbridge.sim.pair import PairSimulation


@pytest.fixture(scope="module")
def pair() -> tuple[PairRetargeter, PairSimulation]:
    require_menagerie()
    pr = PairRetargeter(pair_configs("allegro"))
    starts = np.stack([matrix_from_pose7(r) for r in pr.roots])
    sim = PairSimulation(pr.robots, starts, "table", SimConfig(), [c.name for c in pr.configs])
    return pr, sim


def test_both_bases_follow_their_commands(pair: tuple[PairRetargeter, PairSimulation]) -> None:
    pr, sim = pair
    sim.reset()
    right = np.load(shared_path("data", "human_hand_keypoints_right.npy"))[0]
    kp = np.stack([right @ MIRROR, right])
    w = facing_wrists([0.3])[0]
    w[1, 1, 3] -= 0.05  # the right wrist 5 cm up (camera -y is world +z)
    pr.reset(facing_wrists([0.3])[0])
    for i in range(20):
        cmd = pr.retarget(list(kp), list(w), None, i)
        state = sim.step(cmd)
    right_z = state.states[1].base_pose[2] - sim.base_pose(0)[2]
    assert right_z == pytest.approx(0.05 * pr.workspace.scale, abs=0.01)
    assert state.between == 0.0
    assert state.states[0].robot == pr.robots[0].name
    assert len(state.states[1].qpos) == len(pr.robots[1].joint_names)


def test_a_command_for_the_other_robot_is_refused(
    pair: tuple[PairRetargeter, PairSimulation],
) -> None:
    pr, sim = pair
    cmd = pr.retarget([None, None], [None, None], None, 0)
    with pytest.raises(SimulationError, match="hand 0 runs 'allegro_left'"):
        sim.step((cmd.commands[1], None))
    with pytest.raises(SimulationError, match="needs 2 robots"):
        PairSimulation(pr.robots[:1], np.eye(4)[None])
