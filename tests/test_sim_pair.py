"""Two robot hands in one scene: floating bases, commands by hand, penetrations."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie, shared_path

from handbridge.errors import SimulationError
from handbridge.retarget.pair import MIRROR, PairRetargeter, facing_wrists, pair_configs
from handbridge.sim import SimConfig
from handbridge.sim.base import FloatingBaseConfig, matrix_from_pose7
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


def test_hands_pressed_together_in_the_simulation_stay_apart(
    pair: tuple[PairRetargeter, PairSimulation],
) -> None:
    # the two wrists driven into each other, touching, through and out again (40 frames):
    # the simulated hands (lagging bases and fingers) must not press into each other
    pr, sim = pair
    kp = np.load(shared_path("data", "human_hand_keypoints_right.npy"))
    two = np.stack([kp @ MIRROR, kp], axis=1)
    n = 40
    wrists = facing_wrists(np.abs(np.linspace(-0.25, 0.25, n)), palms="each_other")
    pr.reset(wrists[0])
    sim.reset(np.stack([matrix_from_pose7(r) for r in pr.roots]))
    between, backoffs = [], 0
    for i in range(n):
        cmd = pr.retarget(list(two[200 + i]), list(wrists[i]), None, i)
        backoffs += bool(cmd.pair_backoff.any())
        between.append(sim.step(cmd).between)
    assert backoffs >= 5  # the guard held them apart
    assert max(between) <= pr.guard.settings.penetration_tolerance  # was 4.5 mm


def test_pair_welds_are_checked(pair: tuple[PairRetargeter, PairSimulation]) -> None:
    pr, _ = pair
    with pytest.raises(SimulationError, match=r"weld timeconst 0.003 s is under two"):
        PairSimulation(pr.robots, np.stack([np.eye(4)] * 2), weld=FloatingBaseConfig(0.003))
